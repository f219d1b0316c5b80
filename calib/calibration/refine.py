"""Step (iv) of Zhang's method: the full-scale refinement of eq. (5) and its covariance.

All parameters together -- alpha, gamma (skew), beta, u0, v0, the model's
distortion parameters and a Rodrigues rotation plus translation per view -- are
refined by Levenberg-Marquardt (:mod:`calib.calibration.schur`) minimising

    J = sum_views sum_points w_ij || m_ij - m^(A, k, R_i, t_i, M_j) ||^2     (eq. 5)

with an analytic Jacobian: a point's residual depends on the shared parameters
and its own view's pose only, so ``J^T J`` has the arrow shape of bundle
adjustment and each step solves it by its Schur complement (6x6 blocks per
view, one small shared block), at a cost linear in the number of views. The
sparse Jacobian and its whitened form, which only the checks against scipy's
least_squares need, are built from :meth:`Refinement.jacobian_blocks` in the tests
(tests/support/refinement.py).

Models with an ``r2`` option (``piecewise``) have r2 recomputed at every
evaluation as the largest undistorted radius over all points; its dependence
on the pose of the view holding that point is part of the Jacobian (analytic:
:meth:`calib.models.LensModel.distort_r2_jacobian`).

The weights w_ij are 1 for inliers and 0 for the points the robust refinement
(:mod:`calib.calibration.calibrate`) rejected; parameters can be held fixed (:data:`FIX_NAMES`).
The covariance of the intrinsics and lens parameters, poses marginalised, is
``sigma^2 (J^T J)^-1`` with sigma from the inlier residuals.
"""

from __future__ import annotations

from collections.abc import Collection, Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from calib.calibration.schur import DAMPING_COLD, ArrowSystem, levenberg_marquardt
from calib.calibration.whitening import Whitening, inverse_sqrt
from calib.camera import MAX_IMAGE_SIDE, FloatArray, Intrinsics
from calib.errors import CalibrationError, InvalidInputError, InvalidParameterError
from calib.models import LensModel, model_class
from calib.profiles.profile import INTRINSIC_NAMES
from calib.targets.views import MIN_VIEWS, View

MIN_POINTS_PER_VIEW = 4


#: Stopping tolerances, least_squares' tests (:func:`calib.calibration.schur.levenberg_marquardt`:
#: relative change of J, scaled step, scaled gradient). Measured on Zhang's data and OpenCV's boards: 1e-10 gives
#: the J of 1e-12 to 9 decimals and the focal length to ~1e-8 relative (its std is
#: ~1e-3 relative) with one or two fewer iterations.
FTOL = 1e-10


XTOL = 1e-10


GTOL = 1e-10


#: Default cap on residual evaluations of one refinement.
MAX_NFEV = 200


#: Reciprocal of the largest variance inflation (1 / (1 - R^2)) of a shared
#: parameter in J^T J beyond which the parameters count as not determined.
MIN_RCOND = 1e-12


N_INTRINSICS = len(INTRINSIC_NAMES)


#: What can be held fixed, as OpenCV's CALIB_FIX_* flags: ``skew`` (gamma = 0),
#: ``aspect`` (beta = alpha: square pixels), ``principal-point`` (u0, v0 at the
#: image centre, ((w - 1) / 2, (h - 1) / 2)).
FIX_NAMES = ("skew", "aspect", "principal-point")


def parse_fix(value: str | Collection[str] | None) -> frozenset[str]:
    """The fix flags from ``"skew,aspect"`` or a collection of names.

    Raises:
        InvalidParameterError: naming an unknown flag and the known ones.
    """
    if value is None:
        return frozenset()
    items = value.split(",") if isinstance(value, str) else list(value)
    names = {str(i).strip() for i in items if str(i).strip()}
    unknown = sorted(names - set(FIX_NAMES))
    if unknown:
        raise InvalidParameterError(
            f"unknown fix flag(s) {unknown}; known flags: {', '.join(FIX_NAMES)}"
        )
    return frozenset(names)


def fixed_parameter_names(fix: Collection[str]) -> tuple[str, ...]:
    """The intrinsics a set of fix flags holds (``beta`` is tied to alpha by ``aspect``)."""
    out = []
    if "skew" in fix:
        out.append("gamma")
    if "aspect" in fix:
        out.append("beta")
    if "principal-point" in fix:
        out += ["u0", "v0"]
    return tuple(out)


def cv2_fix_flags(fix: Collection[str]) -> int:
    """The matching ``cv2.calibrateCamera`` flags (it has no skew)."""
    flags = 0
    if "aspect" in fix:
        flags |= cv2.CALIB_FIX_ASPECT_RATIO
    if "principal-point" in fix:
        flags |= cv2.CALIB_FIX_PRINCIPAL_POINT
    return flags


@dataclass(frozen=True)
class Problem:
    """The stacked correspondences of all views."""

    names: tuple[str, ...]
    image_size: tuple[int, int]
    object_points: FloatArray  # (N, 3)
    image_points: FloatArray  # (N, 2)
    view_of_point: NDArray[np.int64]  # (N,)
    starts: NDArray[np.int64]  # (V + 1,)
    views: tuple[View, ...]

    @property
    def n_views(self) -> int:
        return len(self.names)

    @classmethod
    def build(cls, views: Sequence[View], image_size: tuple[int, int]) -> Problem:
        try:
            w, h = (int(v) for v in image_size)
        except (TypeError, ValueError) as exc:
            raise InvalidInputError(
                f"image_size must be (width, height), got {image_size!r}"
            ) from exc
        if not (0 < w <= MAX_IMAGE_SIDE and 0 < h <= MAX_IMAGE_SIDE):
            raise InvalidInputError(
                f"image_size must be positive and at most {MAX_IMAGE_SIDE} px a side, "
                f"got {image_size!r}"
            )
        if len(views) < MIN_VIEWS:
            raise CalibrationError(f"need at least {MIN_VIEWS} views, got {len(views)}")
        objs, imgs = [], []
        for v in views:
            obj = np.asarray(v.object_points, dtype=np.float64)
            img = np.asarray(v.image_points, dtype=np.float64)
            if obj.ndim != 2 or obj.shape[1] != 3 or img.ndim != 2 or img.shape[1] != 2:
                raise InvalidInputError(
                    f"view {v.name!r}: object points must be (N, 3) and image points (N, 2), "
                    f"got {obj.shape} and {img.shape}"
                )
            if len(obj) != len(img):
                raise InvalidInputError(
                    f"view {v.name!r}: {len(obj)} object points but {len(img)} image points"
                )
            if not (np.isfinite(obj).all() and np.isfinite(img).all()):
                raise InvalidInputError(f"view {v.name!r}: points must be finite")
            if np.any(obj[:, 2] != 0.0):
                raise InvalidInputError(f"view {v.name!r}: the target must be planar with Z = 0")
            if (
                len(obj) < MIN_POINTS_PER_VIEW
                or np.linalg.matrix_rank(obj[:, :2] - obj[:, :2].mean(0)) < 2
            ):
                raise CalibrationError(
                    f"view {v.name!r} has too few points ({len(obj)}) or they are collinear: "
                    f"a view needs >= {MIN_POINTS_PER_VIEW} points spanning the plane"
                )
            objs.append(obj)
            imgs.append(img)
        counts = np.array([len(o) for o in objs])
        return cls(
            names=tuple(v.name for v in views),
            image_size=(w, h),
            object_points=np.concatenate(objs),
            image_points=np.concatenate(imgs),
            view_of_point=np.repeat(np.arange(len(views)), counts),
            starts=np.concatenate([[0], np.cumsum(counts)]),
            views=tuple(views),
        )


class Refinement:
    """Residuals and Jacobian blocks of eq. (5) over the packed parameter vector.

    Layout: ``[free intrinsics, distortion (P), (rvec, tvec) per view]``, the
    free intrinsics being ``alpha, gamma, beta, u0, v0`` less those held by
    ``fix``: the full shared vector is ``M @ free + c`` (:meth:`full_globals`).

    Args:
        data: the stacked correspondences.
        model_id, options: the lens model (options other than r2).
        fix: fix flags (:data:`FIX_NAMES`).
        inliers: ``(N,)`` points that count (default all); see :meth:`set_inliers`.
    """

    def __init__(
        self,
        data: Problem,
        model_id: str,
        options: dict[str, Any],
        fix: Collection[str] = (),
        inliers: NDArray[np.bool_] | None = None,
    ) -> None:
        self.data = data
        self.cls = model_class(model_id)
        self.model_id = model_id
        self.options = dict(options)
        self.fix = frozenset(fix)
        self.tracks_r2 = "r2" in self.cls.option_names
        self.n_dist = len(self.cls.param_names_for(**options))
        self.n_full = N_INTRINSICS + self.n_dist
        #: the shared parameters are ``expand @ x[:n_global] + offset`` (fix flags)
        self.expand, self._offset, self._free = _shared_map(self.fix, self.n_dist, data.image_size)
        self.n_global = len(self._free)
        self.n_params = self.n_global + 6 * data.n_views
        n = len(data.image_points)
        width = self.n_global + 6
        self._width = width
        self._X = data.object_points
        self._last_model: tuple[Any, LensModel] | None = None
        self._last_camera: tuple[bytes, FloatArray, FloatArray] | None = None
        self.weights = np.ones(n)
        if inliers is not None:
            self.set_inliers(inliers)

    def set_inliers(self, inliers: NDArray[np.bool_]) -> None:
        """Count only the points flagged True (the others get weight 0)."""
        self.weights = np.asarray(inliers, dtype=np.float64).reshape(-1)

    @property
    def n_inliers(self) -> int:
        return int(np.count_nonzero(self.weights))

    def full_globals(self, x: FloatArray) -> FloatArray:
        """``(5 + P,)`` alpha, gamma, beta, u0, v0 and the distortion at x."""
        return self.expand @ x[: self.n_global] + self._offset

    def pack(
        self, intr: Intrinsics, dist: FloatArray, rvecs: FloatArray, tvecs: FloatArray
    ) -> FloatArray:
        full = np.concatenate([[intr.alpha, intr.gamma, intr.beta, intr.u0, intr.v0], dist])
        poses = np.concatenate([rvecs, tvecs], axis=1).ravel()
        return np.concatenate([full[self._free], poses])

    def unpack_poses(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        poses = x[self.n_global :].reshape(-1, 6)
        return poses[:, :3], poses[:, 3:]

    def camera_points(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Camera-frame points ``(N, 3)`` and ``d X_c / d rvec`` ``(N, 3, 3)``.

        One small matrix product per view (the views' points are contiguous). The
        last result is kept: the solver asks for the residuals at a point and then
        for the Jacobian at the same point.
        """
        key = x.tobytes()
        if self._last_camera is not None and self._last_camera[0] == key:
            return self._last_camera[1], self._last_camera[2]
        rvecs, tvecs = self.unpack_poses(x)
        X2 = self._X[:, :2]  # the target is planar: Z = 0
        pairs = [cv2.Rodrigues(r) for r in rvecs]
        R = np.array([p[0] for p in pairs])[:, :, :2]  # (V, i, j)
        # jac[k] is d R / d rvec_k, row-major: d X_c_i / d rvec_k = sum_j dR_ij X_j
        dR = np.array([p[1] for p in pairs]).reshape(-1, 3, 3, 3)[..., :2]  # (V, k, i, j)
        counts = np.diff(self.data.starts)
        if np.all(counts == counts[0]):  # batched products (e.g. chessboards)
            X = X2.reshape(len(counts), -1, 2)
            cam = (X @ R.transpose(0, 2, 1) + tvecs[:, None, :]).reshape(-1, 3)
            d_rot = (X @ dR.reshape(-1, 9, 2).transpose(0, 2, 1)).reshape(-1, 3, 3)
            d_rot = d_rot.transpose(0, 2, 1)  # (n, i, k)
        else:
            view = self.data.view_of_point
            cam = np.einsum("nij,nj->ni", R[view], X2) + tvecs[view]
            d_rot = np.einsum("nkij,nj->nik", dR[view], X2)
        self._last_camera = (key, cam, d_rot)
        return cam, d_rot

    def model_at(self, x: FloatArray, xy: FloatArray) -> LensModel:
        """The lens model at parameters x (r2 from the points ``xy`` when tracked).

        The last one is kept: the optimiser asks for the residuals and then the
        Jacobian at the same point.
        """
        dist = self.full_globals(x)[N_INTRINSICS:]
        options: dict[str, Any] = dict(self.options)
        if self.tracks_r2:
            options["r2"] = float(np.max(np.hypot(xy[:, 0], xy[:, 1])))
        key = (dist.tobytes(), tuple(sorted(options.items())))
        if self._last_model is not None and self._last_model[0] == key:
            return self._last_model[1]
        model = self.cls(dist, **options)
        self._last_model = (key, model)
        return model

    def predict(self, x: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, LensModel]:
        cam, _ = self.camera_points(x)
        xy = cam[:, :2] / cam[:, 2:3]
        model = self.model_at(x, xy)
        xd = model.distort(xy)
        a, g, b, u0, v0 = self.full_globals(x)[:N_INTRINSICS]
        uv = np.empty_like(xd)
        uv[:, 0] = a * xd[:, 0] + g * xd[:, 1] + u0
        uv[:, 1] = b * xd[:, 1] + v0
        return uv, xy, cam, model

    def residuals(self, x: FloatArray) -> FloatArray:
        uv, _, _, _ = self.predict(x)
        return ((uv - self.data.image_points) * self.weights[:, None]).ravel()

    def extended_rows(
        self, blocks: FloatArray, r2_part: tuple[FloatArray, int] | None, shared_view: int | None
    ) -> tuple[FloatArray, FloatArray | None, int | None]:
        """Jacobian rows in the layout of a whitening.

        ``(2N, S + 6)`` over ``[shared, own pose]`` (shared = intrinsics,
        distortion and, when r2 is tracked, the pose of ``shared_view``), and the
        ``(2N, 6)`` derivative by the pose of the current farthest-point view when
        that is another view.
        """
        ng = self.n_global
        rows = blocks.reshape(-1, self._width)
        if shared_view is None:
            return rows.copy(), None, None
        n2 = len(rows)
        ext = np.zeros((n2, ng + 12))
        ext[:, :ng] = rows[:, :ng]
        ext[:, ng + 6 :] = rows[:, ng:]
        own = np.repeat(self.data.view_of_point == shared_view, 2)
        ext[own, ng : ng + 6] = rows[own, ng:]  # that view's own pose is shared
        ext[own, ng + 6 :] = 0.0
        if r2_part is None:
            return ext, None, None
        dense, m = r2_part
        d = dense.reshape(n2, 6)
        if m == shared_view:
            ext[:, ng : ng + 6] += d
            return ext, None, None
        mine = np.repeat(self.data.view_of_point == m, 2)
        ext[mine, ng + 6 :] += d[mine]
        other = d.copy()
        other[mine] = 0.0
        return ext, other, m

    def jacobian_blocks(self, x: FloatArray) -> tuple[FloatArray, tuple[FloatArray, int] | None]:
        """Per point ``(N, 2, n_global + 6)``: d residual / d (shared, own pose).

        For models tracking r2 also the ``(N, 2, 6)`` d residual / d r2 * d r2 / d pose
        of the view holding the farthest point, with that view's index.
        """
        cam, d_rot = self.camera_points(x)
        z = cam[:, 2]
        xy = cam[:, :2] / z[:, None]
        model = self.model_at(x, xy)
        d_point, d_params = model.jacobian(xy, params=True)
        if d_params is None:  # pragma: no cover - every model returns it when asked
            raise CalibrationError(f"model {self.model_id!r} gave no parameter Jacobian")
        xd = model.distort(xy)
        a, g, b = self.full_globals(x)[:3]
        n = len(xy)
        nf = self.n_full
        ng = self.n_global
        blocks = np.empty((n, 2, self._width))
        # d uv / d (alpha, gamma, beta, u0, v0, distortion); with nothing fixed these
        # are the free shared parameters themselves
        full = blocks[:, :, :nf] if not self.fix else np.empty((n, 2, nf))
        full[:, :, :N_INTRINSICS] = 0.0
        full[:, 0, 0] = xd[:, 0]  # alpha
        full[:, 0, 1] = xd[:, 1]  # gamma
        full[:, 1, 2] = xd[:, 1]  # beta
        full[:, 0, 3] = 1.0  # u0
        full[:, 1, 4] = 1.0  # v0
        full[:, 0, N_INTRINSICS:] = a * d_params[:, 0] + g * d_params[:, 1]
        full[:, 1, N_INTRINSICS:] = b * d_params[:, 1]
        if self.fix:
            blocks[:, :, :ng] = full @ self.expand  # the free shared parameters
        dxy_dpose = _dxy_dpose(xy, z, d_rot)
        # d uv / d xy = A2 @ d xd / d xy, with A2 = [[a, g], [0, b]]
        du = a * d_point[:, 0, :] + g * d_point[:, 1, :]  # (n, 2)
        dv = b * d_point[:, 1, :]
        blocks[:, 0, ng:] = du[:, 0, None] * dxy_dpose[:, 0] + du[:, 1, None] * dxy_dpose[:, 1]
        blocks[:, 1, ng:] = dv[:, 0, None] * dxy_dpose[:, 0] + dv[:, 1, None] * dxy_dpose[:, 1]
        w = self.weights[:, None, None]
        blocks *= w
        if not self.tracks_r2:
            return blocks, None
        m, dr2_dpose = _r2_pose_gradient(xy, dxy_dpose)
        A2 = np.array([[a, g], [0.0, b]])
        duv_dr2 = model.distort_r2_jacobian(xy) @ A2.T  # (n, 2)
        dense = duv_dr2[:, :, None] * dr2_dpose * w
        return blocks, (dense, int(self.data.view_of_point[m]))

    def r2_gradient(self, x: FloatArray) -> tuple[int, FloatArray]:
        """``(view, (6,) d r2 / d pose)`` of the view holding the farthest point.

        Analytic; r2 is a maximum, smooth while the farthest point stays.
        """
        cam, d_rot = self.camera_points(x)
        z = cam[:, 2]
        xy = cam[:, :2] / z[:, None]
        m, grad = _r2_pose_gradient(xy, _dxy_dpose(xy, z, d_rot))
        return int(self.data.view_of_point[m]), grad

    def normal_equations(self, x: FloatArray, r: FloatArray | None = None) -> ArrowSystem:
        """``J^T J`` and ``J^T r`` at x in the arrow form of :mod:`calib.calibration.schur`.

        The shared block is the free intrinsics and distortion and, for a model
        tracking r2, the pose of the view holding the farthest point (every
        residual depends on it through r2); every other view's pose is its own
        6x6 block. Built from the per-point Jacobian blocks, one batched product
        per view, without a sparse matrix. ``r`` is :meth:`residuals` at x when
        the caller has it.
        """
        r = self.residuals(x) if r is None else r
        blocks, r2_part = self.jacobian_blocks(x)
        shared_view = None if r2_part is None else r2_part[1]
        ext, _, _ = self.extended_rows(blocks, r2_part, shared_view)
        s = ext.shape[1] - 6
        V = self.data.n_views
        counts = np.diff(self.data.starts)
        if np.all(counts == counts[0]):  # one batched product (e.g. chessboards)
            E = ext.reshape(V, -1, s + 6)
            H = np.matmul(E.transpose(0, 2, 1), E)
            g = np.einsum("vni,vn->vi", E, r.reshape(V, -1))
        else:
            starts = 2 * self.data.starts
            H = np.empty((V, s + 6, s + 6))
            g = np.empty((V, s + 6))
            for v in range(V):
                part = ext[starts[v] : starts[v + 1]]
                H[v] = part.T @ part
                g[v] = part.T @ r[starts[v] : starts[v + 1]]
        own = np.ones(V, dtype=bool)
        C = H[:, s:, s:].copy()
        B = H[:, :s, s:].copy()
        g_views = g[:, s:].copy()
        shared = np.arange(self.n_global)
        if shared_view is not None:
            own[shared_view] = False  # its pose is in the shared block
            C[shared_view] = np.eye(6)
            B[shared_view] = 0.0
            g_views[shared_view] = 0.0
            shared = np.concatenate([shared, self.n_global + 6 * shared_view + np.arange(6)])
        view_columns = self.n_global + 6 * np.arange(V)[:, None] + np.arange(6)
        return ArrowSystem(
            H[:, :s, :s].sum(axis=0),
            B,
            C,
            g[:, :s].sum(axis=0),
            g_views,
            shared,
            view_columns,
            own,
            0.5 * float(r @ r),
        )

    def whitening(self, x: FloatArray) -> Whitening:
        """The change of variables ``x = T z`` that makes ``J^T J`` the identity at x.

        ``J^T J`` has the arrow shape of bundle adjustment
        (:meth:`normal_equations`): a shared block A, a 6x6 block C_v per view
        and couplings B_v. With the Schur complement
        ``S = A - sum_v B_v C_v^-1 B_v^T``, T has the blocks ``T_ss = S^(-1/2)``,
        ``T_vv = C_v^(-1/2)`` and ``T_vs = -C_v^-1 B_v^T T_ss`` (and ``T_sv = 0``), so
        a residual of view v still depends on z_s and z_v only: ``J T`` keeps the
        sparsity of J. For a model tracking r2 every residual also depends on the
        pose of the view holding the farthest point (through r2), so that pose
        joins the shared block. :func:`covariance` reads the shared block of
        ``(J^T J)^-1 = T T^T`` from it, ``S^-1 = T_ss T_ss^T``.
        """
        eq = self.normal_equations(x)
        A, B, C = eq.A, eq.B, eq.C
        shared_view = None if eq.own.all() else int(np.flatnonzero(~eq.own)[0])
        T_views, inv_views = inverse_sqrt(C)
        C_inv = np.matmul(T_views, T_views.transpose(0, 2, 1))  # C^-1 = C^-1/2 C^-1/2
        C_inv_Bt = C_inv @ B.transpose(0, 2, 1)  # (V, 6, S)
        S = A - (B @ C_inv_Bt).sum(axis=0)
        T_s, inv_s = inverse_sqrt(0.5 * (S + S.T))
        T_cross = -(C_inv_Bt @ T_s)
        shared = eq.shared_columns
        return Whitening(
            T_s, inv_s, T_views, inv_views, T_cross, shared, np.diag(A).copy(), shared_view
        )


def solve(
    problem: Refinement, x0: FloatArray, max_nfev: int = MAX_NFEV, damping: float = DAMPING_COLD
) -> Any:
    """Levenberg-Marquardt from x0 (:func:`calib.calibration.schur.levenberg_marquardt`).

    Each step solves the arrow-shaped normal equations of :meth:`Refinement.normal_equations`
    by their Schur complement, and the stopping tests are least_squares' with
    :data:`FTOL`, :data:`XTOL`, :data:`GTOL`. ``damping`` :data:`DAMPING_WARM`
    starts from a nearby optimum with Gauss-Newton steps.
    """
    return levenberg_marquardt(problem, x0, max_nfev, FTOL, XTOL, GTOL, damping)


def _dxy_dpose(xy: FloatArray, z: FloatArray, d_rot: FloatArray) -> FloatArray:
    """``(N, 2, 6)`` d (x, y) / d (rvec, t) of ``x = X_c / Z_c, y = Y_c / Z_c``.

    With ``d X_c / d (rvec, t) = [d_rot | I]`` (``d_rot`` ``(N, 3, 3)``).
    """
    inv_z = 1.0 / z
    out = np.zeros((len(xy), 2, 6))
    out[:, :, :3] = (d_rot[:, :2, :] - xy[:, :, None] * d_rot[:, 2:3, :]) * inv_z[:, None, None]
    out[:, 0, 3] = out[:, 1, 4] = inv_z
    out[:, :, 5] = -xy * inv_z[:, None]
    return out


def _r2_pose_gradient(xy: FloatArray, dxy_dpose: FloatArray) -> tuple[int, FloatArray]:
    """r2 = |xy_m| of the farthest point m: its derivative follows m's pose only."""
    r = np.hypot(xy[:, 0], xy[:, 1])
    m = int(np.argmax(r))
    return m, (xy[m] / float(r[m])) @ dxy_dpose[m]


def _shared_map(
    fix: frozenset[str], n_dist: int, image_size: tuple[int, int]
) -> tuple[FloatArray, FloatArray, NDArray[np.int64]]:
    """``(M, c, free)``: the shared parameters are ``M @ x_free + c``.

    ``x_free = full[free]`` for a full vector that honours the fix flags.
    """
    n_full = N_INTRINSICS + n_dist
    held = fixed_parameter_names(fix)
    free = [i for i in range(n_full) if i >= N_INTRINSICS or INTRINSIC_NAMES[i] not in held]
    M = np.zeros((n_full, len(free)))
    for j, i in enumerate(free):
        M[i, j] = 1.0
    c = np.zeros(n_full)
    if "aspect" in fix:
        M[2, free.index(0)] = 1.0  # beta = alpha
    if "principal-point" in fix:
        c[3] = (image_size[0] - 1) / 2.0
        c[4] = (image_size[1] - 1) / 2.0
    return M, c, np.asarray(free, dtype=np.int64)
