"""The one generic iterative inverse, for lens models without a closed form.

Damped Newton on ``distort(x) = x_d`` per point, with the model's analytic
2x2 point Jacobian. It stops a point when the (undamped) Newton step falls below
``tol`` (normalized units), or its residual reaches the forward model's
rounding floor, and reports the points that did not get there in
``max_iter`` iterations; they are never returned as if they had converged.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from calib.models.base import LensModel

#: Newton step (normalized units) below which a point counts as converged.
#: 1e-14 is about 100 ulp at r = 1: the inverse is then exact to rounding.
DEFAULT_TOLERANCE = 1e-14
#: A residual (normalized units, relative to max(1, |x_d|)) this small is the
#: forward model's own rounding: the point has converged whatever its step.
RESIDUAL_FLOOR = 4.0 * float(np.finfo(np.float64).eps)
#: Iteration cap. Damped Newton converges quadratically; 50 is ample margin.
DEFAULT_MAX_ITERATIONS = 50
_MAX_HALVINGS = 30


def invert_distortion(
    model: LensModel,
    xy_d: NDArray[np.float64],
    *,
    tol: float = DEFAULT_TOLERANCE,
    max_iter: int = DEFAULT_MAX_ITERATIONS,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Solve ``model.distort(xy) = xy_d`` for ``xy`` by damped Newton.

    Args:
        model: any lens model (forward distortion and its point Jacobian).
        xy_d: distorted normalized points ``(..., 2)``.
        tol: convergence tolerance on the Newton step, normalized units.
        max_iter: iteration cap.

    Returns:
        ``(xy, converged)``: the solution ``(..., 2)`` (NaN where not
        converged) and the convergence mask ``(...)``.
    """
    shape = xy_d.shape[:-1]
    target = np.array(xy_d, dtype=np.float64).reshape(-1, 2)
    x = target.copy()  # the distorted point is the natural start
    converged = np.zeros(len(x), dtype=bool)
    finite = np.isfinite(target).all(axis=1)
    active = np.flatnonzero(finite)
    residual = model.distort(x[active]) - target[active]
    for _ in range(max_iter):
        if active.size == 0:
            break
        J, _ = model.jacobian(x[active], params=False)
        a, b, c, d = J[:, 0, 0], J[:, 0, 1], J[:, 1, 0], J[:, 1, 1]
        det = a * d - b * c
        with np.errstate(divide="ignore", invalid="ignore"):
            step = np.stack(
                [
                    (d * residual[:, 0] - b * residual[:, 1]) / det,
                    (a * residual[:, 1] - c * residual[:, 0]) / det,
                ],
                axis=1,
            )
        norm0 = np.einsum("ij,ij->i", residual, residual)
        scale = np.ones(len(active))
        trial = x[active] - step
        trial_res = model.distort(trial) - target[active]
        worse = ~(np.einsum("ij,ij->i", trial_res, trial_res) <= norm0)
        for _h in range(_MAX_HALVINGS):
            if not worse.any():
                break
            scale[worse] *= 0.5
            trial[worse] = x[active[worse]] - scale[worse, None] * step[worse]
            trial_res[worse] = model.distort(trial[worse]) - target[active[worse]]
            worse[worse] = ~(
                np.einsum("ij,ij->i", trial_res[worse], trial_res[worse]) <= norm0[worse]
            )
        # The undamped step estimates the distance to the root; a damped one
        # can be tiny far from it, so only the undamped one decides.
        step_len = np.abs(step).max(axis=1)
        x[active] = trial
        residual = trial_res
        # Converged: the step is below tol, or the residual is at the forward
        # model's rounding floor (near the fold, where d(r f)/dr is small, one
        # ulp of residual is a step above tol, and no iterate can do better).
        floor = RESIDUAL_FLOOR * np.maximum(1.0, np.abs(target[active]).max(axis=1))
        done = (step_len <= tol * np.maximum(1.0, np.abs(trial).max(axis=1))) | (
            np.abs(residual).max(axis=1) <= floor
        )
        bad = ~np.isfinite(step_len)
        converged[active[done]] = True
        keep = ~(done | bad)
        active = active[keep]
        residual = residual[keep]
    x[~converged] = np.nan
    return x.reshape(*shape, 2), converged.reshape(shape)
