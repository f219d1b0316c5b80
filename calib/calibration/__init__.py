"""Calibration: Zhang's planar method and the robust refinement of every lens model.

- :mod:`calib.calibration.calibrate`: the orchestration (:func:`calibrate`,
  :func:`calibrate_images`);
- :mod:`calib.calibration.refine`: step (iv), eq. (5), and its Jacobian;
  :mod:`calib.calibration.schur`: the Levenberg-Marquardt solver;
  :mod:`calib.calibration.covariance`: the parameters' covariance;
- :mod:`calib.calibration.outliers`: the outlier rule; :mod:`calib.calibration.plausible`:
  what no camera does; :mod:`calib.calibration.selection`: GAIC / GMDL;
- :mod:`calib.calibration.results`: what a fit gives; :mod:`calib.calibration.verdict`:
  the gate's verdicts; :mod:`calib.calibration.gate`: the quality gate.
"""

from calib.calibration.calibrate import calibrate, calibrate_images
from calib.calibration.gate import QualityPolicy, assess
from calib.calibration.results import CalibrationResult, ModelComparison, ViewPose
from calib.calibration.verdict import FAIL, PASS, WARN, Reason, Verdict

__all__ = [
    "FAIL",
    "PASS",
    "WARN",
    "CalibrationResult",
    "ModelComparison",
    "QualityPolicy",
    "Reason",
    "Verdict",
    "ViewPose",
    "assess",
    "calibrate",
    "calibrate_images",
]
