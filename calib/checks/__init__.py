"""How far to trust a profile: projection uncertainty, verification on new views, version diffs.

- :mod:`calib.checks.uncertainty`: the projection uncertainty of a profile's covariance;
- :mod:`calib.checks.verify`: a profile checked against new views of a target;
- :mod:`calib.checks.diff`: where two profiles put the same rays apart.
"""
