"""Camera projections: how a ray in the camera frame becomes normalized image coordinates.

- :mod:`calib.projections.perspective`: the pinhole projection ``(x, y) = (X/Z, Y/Z)``
  that every lens model of :mod:`calib.models` distorts today.

A projection of a wide-angle lens (the angle from the axis rather than its tangent)
is a module beside it.
"""
