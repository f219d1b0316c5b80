"""The whitening ``x = T z`` of the refinement: ``J^T J`` becomes the identity in z.

``J^T J`` of eq. (5) has the arrow shape of bundle adjustment (a shared block, a 6x6
block per view, and their coupling); :class:`Whitening` is its block factor and
inverse, built by :meth:`calib.calibration.refine.Refinement.whitening` and used by the
covariance (:mod:`calib.calibration.covariance`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calib.camera import FloatArray


@dataclass(frozen=True)
class Whitening:
    """The change of variables ``x = T z`` of :meth:`Refinement.whitening` and its inverse.

    z has the layout of x. The shared block s is the intrinsics and distortion
    (columns ``shared_columns``), plus the pose of ``shared_view`` when r2 is
    tracked; every other view v has ``x_v = T_vv z_v + T_vs z_s`` and
    ``x_s = T_ss z_s``.
    """

    T_global: FloatArray  # (S, S)
    inv_global: FloatArray
    T_views: FloatArray  # (V, 6, 6); identity for shared_view
    inv_views: FloatArray
    T_cross: FloatArray  # (V, 6, S); zero for shared_view
    shared_columns: NDArray[np.int64]  # (S,)
    hessian_diagonal: FloatArray  # (S,): diagonal of J^T J over the shared block
    shared_view: int | None = None

    @property
    def row_maps(self) -> FloatArray:
        """``(V, S + 6, S + 6)``: per view, the map from x's to z's derivatives.

        A Jacobian row of view v, ``[d/dx_s, d/dx_v]``, times
        ``[[T_ss, 0], [T_vs, T_vv]]`` is ``[d/dz_s, d/dz_v]``.
        """
        cached = self.__dict__.get("_row_maps")
        if cached is None:
            s = len(self.T_global)
            cached = np.zeros((len(self.T_views), s + 6, s + 6))
            cached[:, :s, :s] = self.T_global
            cached[:, s:, :s] = self.T_cross
            cached[:, s:, s:] = self.T_views
            object.__setattr__(self, "_row_maps", cached)
        return cached

    def x_from_z(self, z: FloatArray) -> FloatArray:
        zs = z[self.shared_columns]
        ng = len(z) - 6 * len(self.T_views)
        poses = np.einsum("vij,vj->vi", self.T_views, z[ng:].reshape(-1, 6)) + self.T_cross @ zs
        x = np.concatenate([z[:ng], poses.ravel()])
        x[self.shared_columns] = self.T_global @ zs
        return x

    def z_gradient(self, g: FloatArray) -> FloatArray:
        """A gradient in x as one in z: ``T^T g`` (the adjoint of :meth:`x_from_z`)."""
        ng = len(g) - 6 * len(self.T_views)
        g_poses = g[ng:].reshape(-1, 6)
        out = np.zeros_like(g)
        zv = np.einsum("vji,vj->vi", self.T_views, g_poses)
        if self.shared_view is not None:
            zv[self.shared_view] = 0.0  # its pose is in the shared block
        out[ng:] = zv.ravel()
        zs = self.T_global.T @ g[self.shared_columns] + np.einsum(
            "vji,vj->i", self.T_cross, g_poses
        )
        out[self.shared_columns] = zs
        return out

    def z_from_x(self, x: FloatArray) -> FloatArray:
        zs = self.inv_global @ x[self.shared_columns]
        ng = len(x) - 6 * len(self.T_views)
        rest = x[ng:].reshape(-1, 6) - self.T_cross @ zs
        poses = np.einsum("vij,vj->vi", self.inv_views, rest)
        z = np.concatenate([x[:ng], poses.ravel()])
        z[self.shared_columns] = zs
        return z


def inverse_sqrt(G: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``(G^(-1/2), G^(1/2))`` of a symmetric PSD matrix ``(..., k, k)``.

    A stack is done at once; eigenvalues are floored at 1e-12 of the largest (so a
    parameter with no effect stays put).
    """
    w, V = np.linalg.eigh(G)
    w = np.maximum(w, 1e-12 * np.maximum(w[..., -1:], 1e-300))
    s = np.sqrt(w)[..., None, :]
    Vt = np.swapaxes(V, -1, -2)
    return (V / s) @ Vt, (V * s) @ Vt
