"""Reference forms of the refinement that only the tests need.

The product solves eq. (5) through the arrow-shaped normal equations
(:meth:`calib.calibration.refine.Refinement.normal_equations`); the tests check them
against scipy's ``least_squares`` and against the sparse Jacobian built here from the
same per-point blocks (:meth:`Refinement.jacobian_blocks`): plain, or in the
variables z of a whitening ``x = T z`` (:class:`calib.calibration.whitening.Whitening`).
:func:`polish` is the warm-started solve the robust refinement once used.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse
from numpy.typing import NDArray

from calib.calibration.refine import Refinement, solve
from calib.calibration.schur import DAMPING_WARM
from calib.calibration.whitening import Whitening
from calib.camera import FloatArray

#: Gauss-Newton steps of :func:`polish` at most.
POLISH_STEPS = 8


def _own_columns(problem: Refinement) -> NDArray[np.int64]:
    """``(2N, n_global + 6)``: the columns of each residual row (shared, then its view's pose)."""
    ng = problem.n_global
    view = problem.data.view_of_point
    cols = np.empty((len(view), ng + 6), dtype=np.int64)
    cols[:, :ng] = np.arange(ng)
    cols[:, ng:] = ng + 6 * view[:, None] + np.arange(6)
    return np.repeat(cols, 2, axis=0)


def _pose_columns(problem: Refinement, view: int, rows: int) -> NDArray[np.int64]:
    return np.broadcast_to(problem.n_global + 6 * view + np.arange(6), (rows, 6))


def _csr(problem: Refinement, data: FloatArray, indices: NDArray[np.int64], width: int) -> Any:
    """Rows of ``width`` entries each (duplicated columns sum, as CSR does)."""
    rows = len(data) // width
    indptr = np.arange(rows + 1, dtype=np.int64) * width
    return scipy.sparse.csr_matrix((data, indices, indptr), shape=(rows, problem.n_params))


def sparse_jacobian(
    problem: Refinement, x: FloatArray, whitening: Whitening | None = None
) -> scipy.sparse.csr_matrix:
    """The sparse ``(2N, n_params)`` Jacobian of ``problem.residuals``, or, given a
    whitening ``x = T z``, that of ``residuals(T z)`` with respect to z.

    Either way a row of view v has entries in the shared columns and v's six pose
    columns only, plus (models tracking r2) the six pose columns of the view holding
    the farthest point.
    """
    blocks, r2_part = problem.jacobian_blocks(x)
    if whitening is not None:
        return _whitened(problem, blocks, r2_part, whitening)
    n2 = 2 * len(blocks)
    width = blocks.shape[2]
    cols = _own_columns(problem)
    if r2_part is None:
        return _csr(problem, blocks.ravel(), cols.ravel(), width)
    dense, m = r2_part  # (n, 2, 6): d residual / d pose of view m through r2
    data = np.concatenate([blocks, dense], axis=2).ravel()
    indices = np.concatenate([cols, _pose_columns(problem, m, n2)], axis=1).ravel()
    return _csr(problem, data, indices, width + 6)


def _whitened(
    problem: Refinement,
    blocks: FloatArray,
    r2_part: tuple[FloatArray, int] | None,
    white: Whitening,
) -> Any:
    ext, other, m = problem.extended_rows(blocks, r2_part, white.shared_view)
    n2 = len(ext)
    s = len(white.T_global)
    starts = 2 * problem.data.starts
    z = np.empty_like(ext)
    for v in range(problem.data.n_views):  # the rows of view v times its row map
        z[starts[v] : starts[v + 1]] = ext[starts[v] : starts[v + 1]] @ white.row_maps[v]
    shared_cols = np.broadcast_to(white.shared_columns, (n2, s))
    own_cols = _own_columns(problem)[:, problem.n_global :]
    if other is None or m is None:
        indices = np.concatenate([shared_cols, own_cols], axis=1).ravel()
        return _csr(problem, z.ravel(), indices, s + 6)
    z[:, :s] += other @ white.T_cross[m]
    data = np.concatenate([z, other @ white.T_views[m]], axis=1).ravel()
    indices = np.concatenate([shared_cols, own_cols, _pose_columns(problem, m, n2)], axis=1)
    return _csr(problem, data, indices.ravel(), s + 12)


def gradient(problem: Refinement, x: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``(r, J^T r)``: the residuals and the gradient of J / 2 in x, from the per-point
    blocks (no sparse matrix is built)."""
    r = problem.residuals(x)
    blocks, r2_part = problem.jacobian_blocks(x)
    ng = problem.n_global
    per_point = np.einsum("nkw,nk->nw", blocks, r.reshape(-1, 2))
    g = np.zeros(problem.n_params)
    g[:ng] = per_point[:, :ng].sum(axis=0)
    starts = problem.data.starts
    counts = np.diff(starts)
    poses = np.add.reduceat(per_point[:, ng:], starts[:-1], axis=0)
    poses[counts == 0] = 0.0
    g[ng:] = poses.ravel()
    if r2_part is not None:
        dense, m = r2_part
        g[ng + 6 * m : ng + 6 * m + 6] += np.einsum("nkw,nk->w", dense, r.reshape(-1, 2))
    return r, g


def polish(
    problem: Refinement, x: FloatArray, max_steps: int = POLISH_STEPS
) -> tuple[FloatArray, int, bool]:
    """Warm-started steps from a point near the optimum: ``(x, steps, converged)``.

    :func:`calib.calibration.refine.solve` with ``DAMPING_WARM`` (Gauss-Newton steps,
    damped only if one fails) and at most ``max_steps`` steps.
    """
    sol = solve(problem, x, max_steps + 1, DAMPING_WARM)
    return sol.x, int(sol.nfev) - 1, bool(sol.success)
