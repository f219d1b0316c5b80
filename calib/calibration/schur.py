"""Levenberg-Marquardt on the arrow-shaped normal equations of bundle adjustment.

In the refinement of eq. (5) a residual depends on the shared parameters
(intrinsics, distortion) and on its own view's pose only, so ``H = J^T J`` has
the arrow shape

    H = [[A,     B_1 ... B_V],
         [B_1^T  C_1        ],
         [...        ...    ],
         [B_V^T          C_V]]          A (S, S), B_v (S, 6), C_v (6, 6)

and a damped Gauss-Newton step ``(H + mu D) delta = -g`` is solved through the
Schur complement ``S = A' - sum_v B_v C_v'^-1 B_v^T`` (primes: damped): V
batched 6x6 solves and one S x S solve, all dense and small, at a cost linear
in the views (Triggs et al., "Bundle adjustment -- a modern synthesis", 2000,
section 6.1).

The iteration is Levenberg-Marquardt with Marquardt's scaling (D = the running
maximum of diag H, as MINPACK) and Nielsen's damping update (Madsen, Nielsen and
Tingleff, "Methods for non-linear least squares problems", 2004, section 3.2).
It stops with the tests of ``scipy.optimize.least_squares`` (ftol on the
relative decrease of the cost, xtol on the scaled step, gtol on the scaled
gradient) and returns a ``scipy.optimize.OptimizeResult`` with the same fields
and status codes, so callers and reports read it like least_squares' result.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import scipy.optimize
from numpy.typing import NDArray

from calib.camera import FloatArray

#: Initial damping relative to diag(H) for a cold start, and for a warm start
#: (a refit from a nearby optimum, where plain Gauss-Newton steps are right).
DAMPING_COLD = 1e-6
DAMPING_WARM = 1e-8
#: Damping after a rejected step is at least this (relative to diag H): a warm
#: start's tiny damping would otherwise need many doublings before it bites.
DAMPING_FLOOR = 1e-6
#: Scaling entries below this share of the largest are raised to it (a parameter
#: without effect on the residuals then stays put instead of dividing by zero).
SCALE_FLOOR = 1e-12

MESSAGES = {
    0: "The maximum number of function evaluations is exceeded.",
    1: "`gtol` termination condition is satisfied.",
    2: "`ftol` termination condition is satisfied.",
    3: "`xtol` termination condition is satisfied.",
    4: "Both `ftol` and `xtol` termination conditions are satisfied.",
}


@dataclass(frozen=True)
class ArrowSystem:
    """``H = J^T J`` and ``g = J^T r`` in arrow form, and where they sit in x.

    Attributes:
        A: ``(S, S)`` the shared block.
        B: ``(V, S, 6)`` shared-by-pose couplings.
        C: ``(V, 6, 6)`` pose blocks; the identity (with B_v = 0, g_v = 0) for a
            view whose pose is in the shared block.
        g_shared: ``(S,)`` and g_views ``(V, 6)``: the gradient ``J^T r``.
        shared_columns: ``(S,)`` the x indices of the shared block.
        view_columns: ``(V, 6)`` the x indices of each view's own pose.
        own: ``(V,)`` False for a view whose pose is in the shared block.
        cost: ``r . r / 2`` at the point.
    """

    A: FloatArray
    B: FloatArray
    C: FloatArray
    g_shared: FloatArray
    g_views: FloatArray
    shared_columns: NDArray[np.int64]
    view_columns: NDArray[np.int64]
    own: NDArray[np.bool_]
    cost: float

    @property
    def n(self) -> int:
        return len(self.shared_columns) + 6 * int(np.count_nonzero(self.own))

    def scatter(self, shared: FloatArray, views: FloatArray, n: int) -> FloatArray:
        """A vector of x's layout ``(n,)`` from its shared and per-view parts."""
        out = np.zeros(n)
        out[self.shared_columns] = shared
        out[self.view_columns[self.own]] = views[self.own]
        return out

    def gradient(self, n: int) -> FloatArray:
        return self.scatter(self.g_shared, self.g_views, n)

    def diagonal(self, n: int) -> FloatArray:
        """The diagonal of H in x's layout (zero in no column)."""
        return self.scatter(np.diag(self.A), np.diagonal(self.C, axis1=1, axis2=2), n)

    def dense(self, n: int) -> FloatArray:
        """H as a dense ``(n, n)`` matrix in x's layout (for tests and small checks)."""
        H = np.zeros((n, n))
        s = self.shared_columns
        H[np.ix_(s, s)] = self.A
        for v in np.flatnonzero(self.own):
            c = self.view_columns[v]
            H[np.ix_(s, c)] = self.B[v]
            H[np.ix_(c, s)] = self.B[v].T
            H[np.ix_(c, c)] = self.C[v]
        return H

    def step(self, damping: FloatArray, n: int) -> FloatArray:
        """``delta`` solving ``(H + diag(damping)) delta = -g`` by the Schur complement.

        Args:
            damping: ``(n,)`` non-negative, in x's layout.
            n: the length of x.
        """
        S = len(self.shared_columns)
        d_shared = damping[self.shared_columns]
        d_views = np.where(self.own[:, None], damping[self.view_columns], 0.0)
        C = self.C + d_views[:, :, None] * np.eye(6)
        # Y_v = C_v'^-1 [B_v^T | g_v]
        rhs = np.concatenate([self.B.transpose(0, 2, 1), self.g_views[:, :, None]], axis=2)
        Y = np.linalg.solve(C, rhs)
        schur = self.A + np.diag(d_shared) - np.einsum("vij,vjk->ik", self.B, Y[:, :, :S])
        b = -self.g_shared + np.einsum("vij,vj->i", self.B, Y[:, :, S])
        try:
            delta_shared = np.linalg.solve(0.5 * (schur + schur.T), b)
        except np.linalg.LinAlgError:
            delta_shared = np.linalg.lstsq(schur, b, rcond=None)[0]
        delta_views = -Y[:, :, S] - np.einsum("vij,j->vi", Y[:, :, :S], delta_shared)
        return self.scatter(delta_shared, delta_views, n)


class ArrowProblem(Protocol):
    """What :func:`levenberg_marquardt` needs of a problem."""

    def residuals(self, x: FloatArray) -> FloatArray: ...

    def normal_equations(self, x: FloatArray, r: FloatArray) -> ArrowSystem: ...


def levenberg_marquardt(
    problem: ArrowProblem,
    x0: FloatArray,
    max_nfev: int,
    ftol: float,
    xtol: float,
    gtol: float,
    damping: float = DAMPING_COLD,
) -> scipy.optimize.OptimizeResult:
    """Minimise ``|residuals(x)|^2 / 2`` from x0 (see the module docstring).

    Args:
        problem: residuals and arrow-shaped normal equations at a point.
        x0: ``(n,)`` the start.
        max_nfev: residual evaluations at most (the start counts as one).
        ftol: least_squares' stopping tolerance on the cost: an accepted step
            lowering the cost by less than ``ftol`` of it (with a gain ratio above
            0.25).
        xtol: least_squares' stopping tolerance on the step: a scaled step below
            ``xtol (xtol + |x|)``.
        gtol: least_squares' stopping tolerance on the gradient: a scaled gradient
            below ``gtol`` (infinity norm).
        damping: initial damping relative to diag(H) (:data:`DAMPING_COLD`, or
            :data:`DAMPING_WARM` from a nearby optimum).

    Returns:
        ``OptimizeResult`` with x, cost, fun (the residuals at x), optimality
        (the infinity norm of the scaled gradient at the last Jacobian: x, or the
        point before a last step that met ftol or xtol), nfev, njev, status
        (least_squares' codes: 0 out of evaluations, 1 gtol, 2 ftol, 3 xtol,
        4 ftol and xtol), success (status > 0) and message.
    """
    x = np.array(x0, dtype=np.float64)
    n = len(x)
    r = problem.residuals(x)
    cost = 0.5 * float(r @ r)
    nfev, njev = 1, 0
    status = 0
    if not math.isfinite(cost):
        return _result(x, r, cost, math.inf, nfev, njev, -1, "the start has non-finite residuals")
    system = problem.normal_equations(x, r)
    njev += 1
    g = system.gradient(n)
    scale = _floored(system.diagonal(n))
    mu, nu = damping, 2.0
    while True:
        optimality = float(np.max(np.abs(g) / np.sqrt(scale), initial=0.0))
        if optimality < gtol:
            status = 1
            break
        if nfev >= max_nfev:
            break
        delta = system.step(mu * scale, n)
        x_new = x + delta
        r_new = problem.residuals(x_new)
        nfev += 1
        cost_new = 0.5 * float(r_new @ r_new)
        predicted = 0.5 * float(mu * delta @ (scale * delta) - g @ delta)
        actual = cost - cost_new if math.isfinite(cost_new) else -math.inf
        ratio = actual / predicted if predicted > 0 else -1.0
        step_norm = float(np.linalg.norm(np.sqrt(scale) * delta))
        x_norm = float(np.linalg.norm(np.sqrt(scale) * x))
        ftol_ok = actual >= 0 and actual < ftol * cost and ratio > 0.25
        xtol_ok = step_norm < xtol * (xtol + x_norm)
        if ratio > 0:
            x, r, cost = x_new, r_new, cost_new
            mu *= max(1.0 / 3.0, 1.0 - (2.0 * ratio - 1.0) ** 3)
            nu = 2.0
        else:
            mu = max(mu * nu, DAMPING_FLOOR)
            nu *= 2.0
        if ftol_ok or xtol_ok:
            status = 4 if (ftol_ok and xtol_ok) else (2 if ftol_ok else 3)
            break
        if nfev >= max_nfev:
            break
        if ratio > 0:
            system = problem.normal_equations(x, r)
            njev += 1
            g = system.gradient(n)
            scale = np.maximum(scale, _floored(system.diagonal(n)))
    return _result(x, r, cost, optimality, nfev, njev, status, MESSAGES[status])


def _floored(diagonal: FloatArray) -> FloatArray:
    top = float(np.max(diagonal, initial=0.0))
    return np.maximum(diagonal, SCALE_FLOOR * top if top > 0 else 1.0)


def _result(
    x: FloatArray,
    r: FloatArray,
    cost: float,
    optimality: float,
    nfev: int,
    njev: int,
    status: int,
    message: str,
) -> scipy.optimize.OptimizeResult:
    return scipy.optimize.OptimizeResult(
        x=x,
        fun=r,
        cost=cost,
        optimality=optimality,
        nfev=nfev,
        njev=njev,
        status=status,
        success=status > 0,
        message=message,
    )
