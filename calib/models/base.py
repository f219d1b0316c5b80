"""The lens-model interface and the shared machinery of radial models.

A model maps undistorted normalized points to distorted ones (``distort``,
the primitive) and back (``undistort``). Radial models (model.md section 2)
are written as a piecewise polynomial ``f(r)`` whose coefficients are affine in
the model's parameters; everything else (f, f', the parameter Jacobian, the
valid radius, the closed-form or iterative inverse) follows from that table,
so a radial model only has to say how its coefficients depend on its
parameters.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import numba as nb
import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.camera import FloatArray, as_points
from calib.errors import InvalidParameterError
from calib.jsonread import shown
from calib.models.iterative import invert_distortion
from calib.models.radial_inverse import CHUNK_POINTS, PARALLEL_MIN_POINTS, RadialInverse
from calib.parallel import run_chunked
from calib.projections import PERSPECTIVE, Projection
from calib.projections.perspective import normalized_of_rays, unit_rays

ParamsLike = Mapping[str, float] | Sequence[float] | NDArray[np.float64]
#: Points (or rays) and the mask of the valid ones: what every inverse returns.
Masked = tuple[FloatArray, NDArray[np.bool_]]
#: An optional affine or homography applied around an inverse (``undistort_mapped``).
Transform = FloatArray | None


class LensModel(ABC):
    """One lens model: an id, named parameters, forward distortion and its inverse."""

    id: ClassVar[str]
    #: True when ``undistort`` is analytic (no iteration).
    closed_form_inverse: ClassVar[bool]
    #: Names of the construction options (e.g. ``r2`` and ``segments``).
    option_names: ClassVar[tuple[str, ...]] = ()
    #: True when every model of this class is OpenCV's ``distCoeffs``
    #: ``(k1, k2, p1, p2, k3)`` (see :meth:`opencv_coefficients`).
    opencv_expressible: ClassVar[bool] = False
    #: True when every model of this class is OpenCV's fisheye ``D`` ``(k1, k2, k3, k4)``
    #: (see :meth:`fisheye_coefficients`).
    fisheye_expressible: ClassVar[bool] = False
    #: What the model distorts (calib.projections): ``r = tan(theta)`` for
    #: perspective models, the angle ``theta`` for angular (wide-angle) ones.
    projection: ClassVar[Projection] = PERSPECTIVE
    #: For models with segments: the option naming the knots' span (``r2``,
    #: ``theta2``) and K when a key names none (calib.models.keys).
    span_option: ClassVar[str | None] = None
    default_segments: ClassVar[int | None] = None

    def __init__(self, params: ParamsLike | None = None, **options: Any) -> None:
        unknown = sorted(set(options) - set(self.option_names))
        if unknown:
            raise InvalidParameterError(
                f"model {self.id!r} takes no option(s) {shown(unknown)}; options are "
                f"{list(self.option_names)}"
            )
        self._options = self._check_options(options)
        names = self.param_names_for(**self._options)
        if params is None:
            params = self.initial_params(**self._options)
        self._vector = _params_vector(self.id, names, params)
        self._names = names

    # -- parameters ---------------------------------------------------------
    @classmethod
    @abstractmethod
    def param_names_for(cls, **options: Any) -> tuple[str, ...]:
        """Parameter names, in order, for the given options."""

    @classmethod
    def initial_params(cls, **options: Any) -> dict[str, float]:
        """Parameters of the undistorted lens, the optimiser's starting point (zeros by default)."""
        return dict.fromkeys(cls.param_names_for(**options), 0.0)

    def _check_options(self, options: dict[str, Any]) -> dict[str, Any]:
        return options

    @property
    def param_names(self) -> tuple[str, ...]:
        return self._names

    @property
    def params(self) -> dict[str, float]:
        """The parameters by name."""
        return dict(zip(self._names, self._vector.tolist(), strict=True))

    @property
    def vector(self) -> FloatArray:
        """The parameters as a vector in ``param_names`` order (a copy)."""
        return self._vector.copy()

    @property
    def options(self) -> dict[str, Any]:
        return dict(self._options)

    def with_params(self, params: ParamsLike, **options: Any) -> LensModel:
        """A new model of the same kind with other parameters (and options)."""
        return type(self)(params, **{**self._options, **options})

    def to_dict(self) -> dict[str, Any]:
        """``{"model": id, "params": {...}, "options": {...}}`` (JSON-ready)."""
        return {"model": self.id, "params": self.params, "options": self.options}

    def opencv_coefficients(self) -> FloatArray | None:
        """OpenCV's ``distCoeffs`` ``(k1, k2, p1, p2, k3)`` of this lens, or None if it has none."""
        return None

    def fisheye_coefficients(self) -> FloatArray | None:
        """OpenCV's fisheye ``D`` ``(k1, k2, k3, k4)`` (``cv2.fisheye``), or None if it has none."""
        return None

    def __repr__(self) -> str:
        opts = "".join(f", {k}={v!r}" for k, v in self._options.items())
        return f"{type(self).__name__}({self.params!r}{opts})"

    # -- geometry -----------------------------------------------------------
    @abstractmethod
    def distort(self, xy: ArrayLike) -> FloatArray:
        """Distort undistorted normalized points ``(..., 2)``; returns ``(..., 2)``."""

    @abstractmethod
    def jacobian(self, xy: ArrayLike, params: bool = True) -> tuple[FloatArray, FloatArray | None]:
        """Derivatives of ``distort`` at ``xy`` ``(..., 2)``.

        Returns:
            ``(d_point, d_params)``: ``(..., 2, 2)`` with ``d_point[..., i, j] =
            d distorted_i / d x_j``, and ``(..., 2, P)`` with respect to the
            parameters in ``param_names`` order (None when ``params`` is False).
        """

    def distort_r2_jacobian(self, xy: ArrayLike) -> FloatArray:
        """``d distort / d r2`` at ``xy`` ``(..., 2)`` with the parameters held.

        For models with the option ``r2``; returns ``(..., 2)``.

        Raises:
            InvalidParameterError: the model has no option r2.
        """
        raise InvalidParameterError(f"model {self.id!r} has no option r2")

    @abstractmethod
    def valid_radius(self, r_max: float = math.inf) -> float:
        """Largest undistorted radius ``<= r_max`` up to which ``r f(r)`` increases (model.md 4)."""

    def undistort(self, xy_d: ArrayLike) -> tuple[FloatArray, NDArray[np.bool_]]:
        """Invert ``distort``.

        Args:
            xy_d: distorted normalized points ``(..., 2)``.

        Returns:
            ``(xy, valid)``: undistorted points ``(..., 2)`` and a mask ``(...)``.
            Points with no pre-image inside the valid radius (or, for an
            iterative inverse, where it did not converge) are NaN and False in
            the mask; they are never folded back.
        """
        pts = as_points(xy_d, "distorted points")
        xy, ok = invert_distortion(self, pts)
        return self._mask_beyond_valid(xy, ok)

    def undistort_mapped(
        self, points: ArrayLike, pre: Transform = None, post: Transform = None
    ) -> Masked:
        """``undistort`` between two transforms, as used for pixels and maps.

        Args:
            points: input points ``(..., 2)``.
            pre: optional ``(2, 3)`` affine map to distorted normalized
                coordinates, applied first (e.g. the first two rows of A^-1).
            post: optional ``(3, 3)`` homography applied to ``(x, y, 1)`` of the
                undistorted point (e.g. ``P @ R``), followed by the division.

        Returns:
            ``(out, valid)`` as for :meth:`undistort`. Models with a closed-form
            inverse do all three steps in one compiled pass.
        """
        pts = as_points(points)
        if pre is not None:
            pts = pts @ pre[:, :2].T + pre[:, 2]
        xy, ok = self.undistort(pts)
        if post is not None:
            rays = xy @ post[:, :2].T + post[:, 2]
            xy = rays[..., :2] / rays[..., 2:3]
        return xy, ok

    def valid_angle(self) -> float:
        """Largest angle from the axis (radians) up to which the lens is valid (model.md 4).

        For a perspective model ``atan(valid_radius())``, always below 90 degrees;
        an angular model may reach beyond.
        """
        return math.atan(self.valid_radius())

    def distort_rays(self, rays: ArrayLike) -> tuple[FloatArray, NDArray[np.bool_]]:
        """Distorted normalized points of camera-frame rays ``(..., 3)`` (any length).

        Returns:
            ``(xy_d, valid)``: ``(..., 2)`` points, NaN where the ray is beyond the
            valid field (for a perspective model: not in front of the camera, or
            beyond the valid radius), and the mask ``(...)``.
        """
        xy, front = normalized_of_rays(as_points(rays, "rays", dim=3))
        with np.errstate(invalid="ignore"):
            ok = front & (np.hypot(xy[..., 0], xy[..., 1]) <= self.valid_radius())
        out = self.distort(np.where(ok[..., None], xy, 0.0))
        return np.where(ok[..., None], out, np.nan), ok

    def undistort_rays(self, xy_d: ArrayLike) -> tuple[FloatArray, NDArray[np.bool_]]:
        """Unit camera-frame rays ``(..., 3)`` of distorted normalized points ``(..., 2)``.

        The one inverse that covers every field: for an angular model rays at or
        beyond 90 degrees from the axis (which :meth:`undistort` masks, having no
        perspective pre-image) are returned too, up to :meth:`valid_angle`.

        Returns:
            ``(rays, valid)``: NaN and False where there is no valid pre-image.
        """
        xy, ok = self.undistort(xy_d)
        return unit_rays(xy), ok

    def _mask_beyond_valid(
        self, xy: FloatArray, ok: NDArray[np.bool_]
    ) -> tuple[FloatArray, NDArray[np.bool_]]:
        r_valid = self.valid_radius()
        if math.isfinite(r_valid):
            with np.errstate(invalid="ignore"):
                ok = ok & (np.hypot(xy[..., 0], xy[..., 1]) <= r_valid)
            xy = np.where(ok[..., None], xy, np.nan)
        return xy, ok


def _params_vector(model_id: str, names: tuple[str, ...], params: ParamsLike) -> FloatArray:
    if isinstance(params, Mapping):
        missing = [n for n in names if n not in params]
        extra = sorted(set(params) - set(names))
        if missing or extra:
            raise InvalidParameterError(
                f"model {model_id!r} takes parameters {list(names)}; "
                + (f"missing {missing}" if missing else "")
                + ("; " if missing and extra else "")
                + (f"unexpected {shown(extra)}" if extra else "")
            )
        values = [params[n] for n in names]
    else:
        values = list(np.asarray(params, dtype=object).reshape(-1))
        if len(values) != len(names):
            raise InvalidParameterError(
                f"model {model_id!r} takes {len(names)} parameters {list(names)}, got {len(values)}"
            )
    out = np.empty(len(names))
    for i, (name, value) in enumerate(zip(names, values, strict=True)):
        try:
            v = float(value)
        except (TypeError, ValueError, OverflowError) as exc:
            raise InvalidParameterError(
                f"parameter {name} must be a finite number, got {shown(value)}"
            ) from exc
        if not math.isfinite(v):
            raise InvalidParameterError(f"parameter {name} must be finite, got {v}")
        out[i] = v
    return out


@nb.njit(cache=True, inline="always", error_model="numpy")
def _eval_one(
    ri: float, knots: NDArray[np.float64], coeffs: NDArray[np.float64]
) -> tuple[float, float, int]:
    """f(r), f'(r) and the segment index of a piecewise polynomial at one radius (Horner)."""
    n_seg, n_c = coeffs.shape
    s = 0
    while s < n_seg - 1 and ri > knots[s]:
        s += 1
    v = coeffs[s, n_c - 1]
    d = 0.0
    for j in range(n_c - 2, -1, -1):
        d = d * ri + v
        v = v * ri + coeffs[s, j]
    return v, d, s


@nb.njit(cache=True, error_model="numpy")
def _eval_piecewise_poly_serial(
    r: FloatArray, knots: FloatArray, coeffs: FloatArray,
    f: FloatArray, df: FloatArray, seg: NDArray[np.int64],
) -> None:  # fmt: skip
    for i in range(r.shape[0]):
        f[i], df[i], seg[i] = _eval_one(r[i], knots, coeffs)


@nb.njit(cache=True, nogil=True, parallel=True, error_model="numpy")
def _eval_piecewise_poly_chunk(
    start: int, stop: int, r: FloatArray, knots: FloatArray, coeffs: FloatArray,
    f: FloatArray, df: FloatArray, seg: NDArray[np.int64],
) -> None:  # fmt: skip
    """Points ``[start, stop)`` (a chunk for calib.parallel.run_chunked)."""
    for i in nb.prange(start, stop):
        f[i], df[i], seg[i] = _eval_one(r[i], knots, coeffs)


#: Radii beyond this (normalized; 89.99994 degrees off-axis) are not lens geometry:
#: the valid radius of a lens that never turns over is reported as this cap.
RADIUS_CAP = 1e6
# g below this counts as zero: the lens is at its fold there (g(0) = f(0) = 1).
_G_ZERO = 1e-9


def _first_nonpositive(coeffs: FloatArray, lo: float, hi: float) -> float | None:
    """First r in [lo, hi] where g = d(r f)/dr = sum (j+1) c_j r^j reaches zero, or None.

    The polynomial is rescaled to s = r / hi and terms negligible on [0, 1] are
    dropped before taking roots, so tiny leading coefficients cannot overflow
    the companion matrix. A near-double root (g touching zero) counts.
    """
    g = coeffs * np.arange(1, len(coeffs) + 1)
    if np.polyval(g[::-1], lo) <= _G_ZERO:
        return lo
    scaled = g * hi ** np.arange(len(g))
    big = np.abs(scaled).max()
    keep = np.flatnonzero(np.abs(scaled) > 1e-15 * big)
    scaled = scaled[: keep[-1] + 1]
    if len(scaled) < 2:
        return None
    candidates = []
    for z in np.roots(scaled[::-1]):
        r = float(z.real) * hi
        if lo < r <= hi and (
            abs(z.imag) <= 1e-12 * max(1.0, abs(z.real)) or np.polyval(g[::-1], r) <= _G_ZERO
        ):
            candidates.append(r)
    return min(candidates) if candidates else None


def evaluate_table(
    r: FloatArray, knots: FloatArray, coeffs: FloatArray
) -> tuple[FloatArray, FloatArray, NDArray[np.int64]]:
    """f, f' and the segment index of a piecewise polynomial table at ``r`` (any shape).

    ``coeffs`` ``(S, D+1)`` in ascending powers, ``knots`` ``(S-1,)``; beyond the
    last knot the last segment continues. Large arrays run on the library's threads.
    """
    flat = np.ascontiguousarray(r, dtype=np.float64).reshape(-1)
    f = np.empty_like(flat)
    df = np.empty_like(flat)
    seg = np.empty(flat.shape, dtype=np.int64)
    args = (flat, knots, coeffs, f, df, seg)
    if flat.size >= PARALLEL_MIN_POINTS:
        run_chunked(_eval_piecewise_poly_chunk, flat.size, args, CHUNK_POINTS)
    else:
        _eval_piecewise_poly_serial(*args)
    shape = np.shape(r)
    return f.reshape(shape), df.reshape(shape), seg.reshape(shape)


def table_param_jacobian(
    r: FloatArray, knots: FloatArray, coeffs: FloatArray, coeff_jac: FloatArray
) -> FloatArray:
    """D f(r) / d params of a table whose coefficients are affine in them: ``r.shape + (P,)``."""
    _, _, seg = evaluate_table(r, knots, coeffs)
    powers = r[..., None] ** np.arange(coeffs.shape[1])  # (..., D+1)
    jac: FloatArray = np.einsum("...j,...jp->...p", powers, coeff_jac[seg])
    return jac


def first_fold(knots: FloatArray, coeffs: FloatArray, cap: float) -> float:
    """The first ``r <= cap`` where ``d(r f)/dr`` of a table reaches zero, or ``cap`` (model.md 4)."""
    result = cap
    n_seg = coeffs.shape[0]
    for s in range(n_seg):
        lo = 0.0 if s == 0 else float(knots[s - 1])
        hi = min(float(knots[s]) if s < n_seg - 1 else math.inf, result)
        if lo >= result:
            break
        first = _first_nonpositive(coeffs[s], lo, hi)
        if first is not None:
            return first
    return result


class TabulatedModel(LensModel):
    """A lens whose function is a piecewise polynomial table in one radial variable.

    The variable is the perspective radius r for a radial model, the angle
    theta for an angular one (:mod:`calib.models.angular`). Subclasses provide
    :meth:`coefficient_table`: the knots and the coefficients of each segment as
    an affine function of the parameters. Beyond the last knot the last segment
    is continued.
    """

    def __init__(self, params: ParamsLike | None = None, **options: Any) -> None:
        super().__init__(params, **options)
        knots, base, jac = self.coefficient_table()
        self._knots = np.ascontiguousarray(knots, dtype=np.float64)
        self._coeff_jac = jac  # (S, D+1, P)
        self._coeffs = np.ascontiguousarray(base + jac @ self._vector)  # (S, D+1)
        self._inverse: RadialInverse | None = None

    @abstractmethod
    def coefficient_table(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(knots (S-1,), base (S, D+1), jac (S, D+1, P))``.

        The coefficients of the function on segment s, in ascending powers of
        its variable, are ``base[s] + jac[s] @ params``; ``knots`` are the values
        of the variable between segments.
        """

    @property
    def knots(self) -> FloatArray:
        return self._knots.copy()

    @property
    def coefficients(self) -> FloatArray:
        """``(S, D+1)`` coefficients per segment, ascending powers of the variable."""
        return self._coeffs.copy()

    def _table_at(self, v: ArrayLike) -> tuple[FloatArray, FloatArray, NDArray[np.int64]]:
        return evaluate_table(np.asarray(v, dtype=np.float64), self._knots, self._coeffs)

    def _table_param_jacobian(self, v: ArrayLike) -> FloatArray:
        vv = np.asarray(v, dtype=np.float64)
        return table_param_jacobian(vv, self._knots, self._coeffs, self._coeff_jac)


def radial_point_jacobian(pts: FloatArray, F: FloatArray, dFr: FloatArray) -> FloatArray:
    """``(..., 2, 2)`` Jacobian of ``x F(|x|)``: ``F I + (F'(r)/r) x x^T`` (``dFr`` = F'(r)/r)."""
    x, y = pts[..., 0], pts[..., 1]
    J = np.empty((*pts.shape[:-1], 2, 2))
    J[..., 0, 0] = F + dFr * x * x
    J[..., 0, 1] = dFr * x * y
    J[..., 1, 0] = J[..., 0, 1]
    J[..., 1, 1] = F + dFr * y * y
    return J


class RadialModel(TabulatedModel):
    """A radial model ``x_d = x f(r)`` with f a piecewise polynomial in r (a table in r)."""

    #: True when ``distort`` is exactly ``x f(r)`` (no other terms), so fused
    #: kernels may evaluate the coefficient table directly.
    purely_radial: ClassVar[bool] = True

    def __init__(self, params: ParamsLike | None = None, **options: Any) -> None:
        super().__init__(params, **options)
        self._r_valid_inf: float | None = None

    def _evaluate(self, r: FloatArray) -> tuple[FloatArray, FloatArray, NDArray[np.int64]]:
        return self._table_at(r)

    def radial_function(self, r: ArrayLike) -> FloatArray:
        """f(r) for undistorted radii ``r`` (any shape)."""
        return self._evaluate(np.asarray(r, dtype=np.float64))[0]

    def radial_derivative(self, r: ArrayLike) -> FloatArray:
        """f'(r) for undistorted radii ``r`` (any shape)."""
        return self._evaluate(np.asarray(r, dtype=np.float64))[1]

    def radial_param_jacobian(self, r: ArrayLike) -> FloatArray:
        """The derivative d f(r) / d params, shape ``r.shape + (P,)``."""
        return self._table_param_jacobian(r)

    def distort(self, xy: ArrayLike) -> FloatArray:
        pts = as_points(xy)
        r = np.hypot(pts[..., 0], pts[..., 1])
        f = self.radial_function(r)
        return pts * f[..., None]

    def jacobian(self, xy: ArrayLike, params: bool = True) -> tuple[FloatArray, FloatArray | None]:
        pts = as_points(xy)
        r = np.hypot(pts[..., 0], pts[..., 1])
        f, df, _ = self._evaluate(r)
        with np.errstate(invalid="ignore", divide="ignore"):
            dfr = np.where(r > 0, df / r, 0.0)  # f'(r)/r; the r -> 0 limit multiplies 0
        J = radial_point_jacobian(pts, f, dfr)
        if not params:
            return J, None
        dp = self.radial_param_jacobian(r)
        return J, pts[..., :, None] * dp[..., None, :]

    def valid_radius(self, r_max: float = math.inf) -> float:
        if math.isinf(r_max) and self._r_valid_inf is not None:
            return self._r_valid_inf
        result = first_fold(self._knots, self._coeffs, min(r_max, RADIUS_CAP))
        if math.isinf(r_max):
            self._r_valid_inf = result
        return result

    def undistort(self, xy_d: ArrayLike) -> tuple[FloatArray, NDArray[np.bool_]]:
        if not self.closed_form_inverse:
            return super().undistort(xy_d)
        return self.undistort_mapped(xy_d)

    def undistort_mapped(
        self, points: ArrayLike, pre: Transform = None, post: Transform = None
    ) -> Masked:
        if not self.closed_form_inverse:
            return super().undistort_mapped(points, pre, post)
        pts = as_points(points, "distorted points")
        if self._inverse is None:
            self._inverse = RadialInverse(self._knots, self._coeffs, self.valid_radius())
        return self._inverse(pts, pre=pre, post=post)
