"""Camera projections: how a ray in the camera frame becomes the radius a lens model distorts.

Every lens model names its projection (:attr:`calib.models.base.LensModel.projection`):

- :data:`PERSPECTIVE` (:mod:`calib.projections.perspective`): the pinhole projection
  ``(x, y) = (X/Z, Y/Z)``; the model distorts ``r = tan(theta)``. The radial
  models (``r2r4``, ``r1r2``, ``piecewise``, ``opencv5``) are perspective.
- :data:`ANGULAR` (:mod:`calib.projections.angular`): the model distorts the angle
  ``theta`` from the optical axis itself (``piecewise-theta``, ``kannala-brandt``),
  so a ray at or beyond 90 degrees has a distorted image although it has no
  point on the z = 1 plane.

Both meet in the same distorted normalized coordinates ``x_d`` (pixels are
``A (x_d, 1)``), so everything after the lens (the camera matrix, maps, pixels)
is one code path.
"""

from typing import Literal

#: The projections a lens model may name.
Projection = Literal["perspective", "angular"]
PERSPECTIVE: Projection = "perspective"
ANGULAR: Projection = "angular"

__all__ = ["ANGULAR", "PERSPECTIVE", "Projection"]
