"""Zhang's planar calibration with a full-scale refinement of every lens model.

Steps (i)-(iii) of Zhang's method (homographies, closed-form intrinsics and
extrinsics, a first distortion estimate) come from ``cv2.calibrateCamera``
with the ``r2r4`` model (no tangential terms, k3 fixed). Step (iv) is ours
(model.md section 5): all parameters together -- alpha, gamma (skew), beta,
u0, v0, the model's distortion parameters and a Rodrigues rotation plus
translation per view -- are refined by ``scipy.optimize.least_squares``
minimising

    J = sum_views sum_points || m_ij - m^(A, k, R_i, t_i, M_j) ||^2     (eq. 5)

with an analytic sparse Jacobian: a point's residual depends on the shared
parameters and its own view's pose only, so the Jacobian's size and the cost of
an iteration grow linearly with the number of views. The solver (trust region
with LSMR on the sparse Jacobian) works in variables whitened by the Schur
complement of ``J^T J``, which keeps that sparsity and makes each LSMR solve
take a few iterations.

Models with an ``r2`` option (``piecewise``) have r2 recomputed at every
evaluation as the largest undistorted radius over all points; its dependence
on the pose of the view holding that point is part of the Jacobian.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import cv2
import numpy as np
import scipy.linalg
import scipy.optimize
import scipy.sparse
from numpy.typing import NDArray

from calib.camera import FloatArray, Intrinsics
from calib.detect import Detection, board_points, detect_corners
from calib.errors import CalibrationError, InvalidInputError, InvalidParameterError
from calib.models import MODELS, LensModel, model_class, model_from_dict
from calib.profile import ParameterCovariance, Profile
from calib.selection import REFERENCE_MODEL, Selection, select

Progress = Callable[[str, float], None]

#: The model of steps (i)-(iii) (cv2.calibrateCamera with k1, k2 only).
INIT_MODEL = REFERENCE_MODEL
INIT_FLAGS = cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST
#: The fits of ``model="all"``: key -> (model id, options other than r2).
ALL_FITS: dict[str, tuple[str, dict[str, int]]] = {
    "r2r4": ("r2r4", {}),
    "r1r2": ("r1r2", {}),
    "piecewise": ("piecewise", {"segments": 2}),
    "piecewise-3": ("piecewise", {"segments": 3}),
    "piecewise-4": ("piecewise", {"segments": 4}),
    "opencv5": ("opencv5", {}),
}
MIN_VIEWS = 3
#: Largest image side (OpenCV takes sizes as int; no sensor comes near this).
MAX_IMAGE_SIDE = 100_000
MIN_POINTS_PER_VIEW = 4
#: Views whose board normal is within this angle of the optical axis carry no
#: focal-length information; if every view is, the problem is degenerate.
MIN_TILT_DEG = 2.0
#: Plausible cameras: fy / fx within this factor of 1, focal length below this
#: many image diagonals (a field of view of ~0.06 deg).
MAX_ASPECT = 5.0
MAX_FOCAL_DIAGONALS = 1000.0
#: least_squares stopping tolerances (relative change of J, of the parameters,
#: scaled gradient). Measured on Zhang's data and OpenCV's boards: 1e-10 gives
#: the J of 1e-12 to 9 decimals and the focal length to ~1e-8 relative (its std is
#: ~1e-3 relative) with one or two fewer iterations.
FTOL = 1e-10
XTOL = 1e-10
GTOL = 1e-10
MAX_NFEV = 200
#: Evaluations of the first leg of the refinement (see _solve).
FIRST_LEG_NFEV = 2
#: LSMR (the sparse trust-region solver) tolerances and iteration cap per
#: parameter: with scipy's defaults (1e-6, min(m, n) iterations) the steps are too
#: rough and the refinement stalls short of the optimum (measured: 200 evaluations
#: without converging on Zhang's data); these make each step as good as a dense solve.
LSMR_TOL = 1e-8
LSMR_ITER_PER_PARAM = 10
#: Relative step of the forward difference d distort / d r2: truncation ~1e-7,
#: rounding ~1e-9 relative.
R2_STEP = 1e-7
#: Reciprocal of the largest variance inflation (1 / (1 - R^2)) of a shared
#: parameter in J^T J beyond which the parameters count as not determined.
MIN_RCOND = 1e-12

N_INTRINSICS = 5
INTRINSIC_NAMES = ("alpha", "gamma", "beta", "u0", "v0")


@dataclass(frozen=True)
class View:
    """Correspondences of one view of a planar target.

    Attributes:
        name: the image's name.
        object_points: ``(N, 3)`` target points, Z = 0.
        image_points: ``(N, 2)`` their pixels in this view.
    """

    name: str
    object_points: FloatArray
    image_points: FloatArray


@dataclass(frozen=True)
class ViewPose:
    """A refined view: rotation (Rodrigues) and translation camera-from-target, and its RMS."""

    name: str
    rvec: FloatArray
    tvec: FloatArray
    rms: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "rvec": self.rvec.tolist(),
            "tvec": self.tvec.tolist(),
            "rms": self.rms,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ViewPose:
        return cls(
            str(data["name"]),
            np.asarray(data["rvec"], dtype=np.float64),
            np.asarray(data["tvec"], dtype=np.float64),
            float(data["rms"]),
        )


@dataclass(frozen=True)
class Convergence:
    """How the refinement ended (scipy's status and message, counts, time)."""

    success: bool
    status: int
    message: str
    nfev: int
    njev: int
    optimality: float
    seconds: float

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass(frozen=True)
class CalibrationResult:
    """One refined calibration.

    Attributes:
        name: fit key (``"piecewise-3"`` for 3 segments; the model id otherwise).
        model: the fitted lens model (its options include r2 for piecewise).
        intrinsics: the fitted camera matrix.
        image_size: ``(width, height)``.
        views: per-view poses and RMS, in input order.
        residuals: ``(N, 2)`` observed minus predicted pixels, views concatenated.
        J: sum of squared residuals (eq. 5), px^2.
        std: standard deviations of intrinsics and distortion parameters by name.
        r_points: largest undistorted radius among the feature points.
        r_corners: undistorted radius of the farthest image corner (NaN if it has
            no pre-image inside the valid radius).
        valid_radius: largest radius up to ``r_corners`` where r f(r) increases.
        monotonic: r f(r) increases out to every image corner.
        convergence: the optimiser's report.
        gaic, gmdl: selection scores when fitted as part of a comparison.
        covariance: the parameter covariance and coverage (projection uncertainty).
    """

    name: str
    model: LensModel
    intrinsics: Intrinsics
    image_size: tuple[int, int]
    views: tuple[ViewPose, ...]
    residuals: FloatArray
    J: float
    std: dict[str, float]
    r_points: float
    r_corners: float
    valid_radius: float
    monotonic: bool
    convergence: Convergence
    gaic: float | None = None
    gmdl: float | None = None
    covariance: ParameterCovariance | None = None

    @property
    def N(self) -> int:
        return int(self.residuals.shape[0])

    @property
    def p(self) -> int:
        """Distortion degrees of freedom (model.md section 6)."""
        return len(self.model.param_names)

    @property
    def rms(self) -> float:
        return math.sqrt(self.J / self.N)

    @property
    def r2(self) -> float | None:
        value = self.model.options.get("r2")
        return None if value is None else float(value)

    @property
    def per_view_rms(self) -> dict[str, float]:
        return {v.name: v.rms for v in self.views}

    def to_dict(self, residuals: bool = True) -> dict[str, Any]:
        """JSON-ready dict; :meth:`from_dict` reads it back."""
        out: dict[str, Any] = {
            "name": self.name,
            **self.model.to_dict(),
            "intrinsics": self.intrinsics.to_dict(),
            "image_size": list(self.image_size),
            "N": self.N,
            "p": self.p,
            "J": self.J,
            "rms": self.rms,
            "gaic": self.gaic,
            "gmdl": self.gmdl,
            "std": {k: _finite_or_none(v) for k, v in self.std.items()},
            "r_points": self.r_points,
            "r_corners": _finite_or_none(self.r_corners),
            "valid_radius": _finite_or_none(self.valid_radius),
            "monotonic": self.monotonic,
            "views": [v.to_dict() for v in self.views],
            "convergence": self.convergence.to_dict(),
        }
        if self.r2 is not None:
            out["r2"] = self.r2
        if self.covariance is not None:
            out["covariance"] = self.covariance.to_dict()
        if residuals:
            out["residuals"] = self.residuals.tolist()
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> CalibrationResult:
        """Inverse of :meth:`to_dict` (with residuals).

        Raises:
            InvalidInputError: a field missing or malformed.
        """
        try:
            views = tuple(ViewPose.from_dict(v) for v in data["views"])
            return cls(
                name=str(data["name"]),
                model=model_from_dict(data),
                intrinsics=Intrinsics.from_dict(data["intrinsics"]),
                image_size=(int(data["image_size"][0]), int(data["image_size"][1])),
                views=views,
                residuals=np.asarray(data["residuals"], dtype=np.float64).reshape(-1, 2),
                J=float(data["J"]),
                std={str(k): _none_to_nan(v) for k, v in data["std"].items()},
                r_points=float(data["r_points"]),
                r_corners=_none_to_nan(data["r_corners"]),
                valid_radius=_none_to_nan(data["valid_radius"]),
                monotonic=bool(data["monotonic"]),
                convergence=Convergence(**data["convergence"]),
                gaic=data.get("gaic"),
                gmdl=data.get("gmdl"),
                covariance=(
                    ParameterCovariance.from_dict(data["covariance"])
                    if data.get("covariance") is not None
                    else None
                ),
            )
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            raise InvalidInputError(f"malformed calibration result: {exc!r}") from exc

    def to_profile(self) -> Profile:
        """The profile the maps and the service use, with the quality figures."""
        quality = {
            "fit": self.name,
            "rms": self.rms,
            "J": self.J,
            "N": self.N,
            "p": self.p,
            "per_view_rms": self.per_view_rms,
            "std": {k: _finite_or_none(v) for k, v in self.std.items()},
            "r_points": self.r_points,
            "r_corners": _finite_or_none(self.r_corners),
            "valid_radius": _finite_or_none(self.valid_radius),
            "monotonic": self.monotonic,
            "converged": self.convergence.success,
        }
        if self.gaic is not None:
            quality["gaic"] = self.gaic
            quality["gmdl"] = self.gmdl
        return Profile(self.intrinsics, self.model, self.image_size, quality, self.covariance)


@dataclass(frozen=True)
class ModelComparison:
    """Every model of ``model="all"`` fitted on the same correspondences."""

    fits: dict[str, CalibrationResult]
    selection: dict[str, Any]
    failed: dict[str, str] = field(default_factory=dict)

    @property
    def best(self) -> CalibrationResult:
        """The ``auto`` choice: the GAIC winner among models with a closed-form inverse."""
        return self.fits[self.selection["auto"]]

    def to_dict(self, residuals: bool = True) -> dict[str, Any]:
        out: dict[str, Any] = {
            "fits": {k: f.to_dict(residuals) for k, f in self.fits.items()},
            "selection": dict(self.selection),
        }
        if self.failed:
            out["failed"] = dict(self.failed)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ModelComparison:
        try:
            fits = {str(k): CalibrationResult.from_dict(v) for k, v in data["fits"].items()}
            return cls(fits, dict(data["selection"]), dict(data.get("failed", {})))
        except (KeyError, TypeError, AttributeError) as exc:
            raise InvalidInputError(f"malformed model comparison: {exc!r}") from exc


def _finite_or_none(value: float) -> float | None:
    return value if math.isfinite(value) else None


def _none_to_nan(value: float | None) -> float:
    return math.nan if value is None else float(value)


# -- entry points ---------------------------------------------------------------


def calibrate(
    views: Sequence[View],
    image_size: tuple[int, int],
    model: str = "piecewise",
    *,
    segments: int = 2,
    progress: Progress | None = None,
) -> CalibrationResult | ModelComparison:
    """Calibrate a camera from planar-target correspondences.

    Args:
        views: at least 3 views, each with >= 4 points of a planar target (Z = 0).
        image_size: ``(width, height)`` of the images.
        model: a key of :data:`calib.models.MODELS`, ``"piecewise-K"``,
            ``"all"`` (every model of :data:`ALL_FITS`) or ``"auto"`` (the same
            comparison; its ``best`` is the GAIC winner among models with a
            closed-form inverse).
        segments: K for ``model="piecewise"``.
        progress: called with ``(stage, fraction done)``.

    Returns:
        A :class:`CalibrationResult`, or a :class:`ModelComparison` for
        ``"all"`` and ``"auto"``.

    Raises:
        CalibrationError: fewer than 3 usable views, degenerate poses (all
            boards parallel to the image plane, too few points), a fit that is
            not monotonic over the radius its points cover.
        InvalidInputError: malformed correspondences or image size.
        UnknownModelError: unknown model.

    Example:
        >>> from calib.simulate import virtual_camera
        >>> cam = virtual_camera(1)
        >>> fit = calibrate(cam.views(), cam.image_size, "r2r4")
        >>> round(fit.intrinsics.alpha, 6)
        200.0
    """
    data = _Problem.build(views, image_size)
    if model in ("all", "auto"):
        return _compare(data, progress)
    model_id, options = _fit_spec(model, segments)
    if progress:
        progress(f"fit {model}", 0.0)
    init = _initialise(data)
    result = _refine(data, init, model_id, options, _fit_name(model_id, options))
    if progress:
        progress(f"fit {model}", 1.0)
    return result


def views_from_detections(
    detections: Sequence[Detection], pattern: tuple[int, int], square_size: float
) -> list[View]:
    """The views of the detections that found the board (the others are skipped)."""
    obj = board_points(pattern, square_size)
    return [View(d.name, obj, d.corners) for d in detections if d.corners is not None]


def detect_images(
    images: Sequence[tuple[str, NDArray[Any]]],
    pattern: tuple[int, int],
    square_size: float,
    progress: Progress | None = None,
) -> list[Detection]:
    """Detect the chessboard in every image (the detection of every calibration and check).

    Args:
        images: ``(name, image)`` pairs, grayscale ``(H, W)`` or BGR.
        pattern: ``(columns, rows)`` of inner corners.
        square_size: square side in user units.
        progress: called with ``("detect NAME", fraction)`` per image.

    Raises:
        InvalidInputError: no images, images of different sizes, a bad pattern or square size.
    """
    if not images:
        raise InvalidInputError("no images given")
    board_points(pattern, square_size)  # validate before the (slow) detection
    detections: list[Detection] = []
    for i, (name, image) in enumerate(images):
        if progress:
            progress(f"detect {name}", i / len(images))
        detections.append(detect_corners(image, pattern, name))
    if progress:
        progress("detect", 1.0)
    if len({d.image_size for d in detections}) != 1:
        listing = ", ".join(f"{d.name} {d.image_size[0]}x{d.image_size[1]}" for d in detections)
        raise InvalidInputError(f"images have different sizes: {listing}")
    return detections


def calibrate_images(
    images: Sequence[tuple[str, NDArray[Any]]],
    pattern: tuple[int, int],
    square_size: float,
    model: str = "piecewise",
    *,
    segments: int = 2,
    progress: Progress | None = None,
) -> tuple[list[Detection], CalibrationResult | ModelComparison]:
    """Detect the chessboard in every image and calibrate on those where it was found.

    Args:
        images: ``(name, image)`` pairs, grayscale ``(H, W)`` or BGR.
        pattern: ``(columns, rows)`` of inner corners.
        square_size: square side in user units.
        model, segments: as for :func:`calibrate`.
        progress: called with ``("detect NAME", fraction)`` per image, then by the fit.

    Returns:
        ``(detections, result)``; rejected images keep their reason in ``detections``.

    Raises:
        InvalidInputError: images of different sizes, no images, a bad pattern or square size.
        CalibrationError: fewer than 3 images with the board found (their reasons listed).
    """
    detections = detect_images(images, pattern, square_size, progress)
    sizes = {d.image_size for d in detections}
    views = views_from_detections(detections, pattern, square_size)
    if len(views) < MIN_VIEWS:
        rejected = "; ".join(f"{d.name}: {d.reason}" for d in detections if not d.ok)
        raise CalibrationError(
            f"need at least {MIN_VIEWS} images with the {pattern[0]}x{pattern[1]} board found, "
            f"got {len(views)} of {len(detections)}"
            + (f" (rejected: {rejected})" if rejected else "")
        )
    return detections, calibrate(views, sizes.pop(), model, segments=segments, progress=progress)


# -- model keys -----------------------------------------------------------------


def _fit_spec(model: str, segments: int) -> tuple[str, dict[str, int]]:
    """``(model id, options)`` for a model key (``"piecewise-3"``: 3 segments).

    Raises:
        UnknownModelError: not a registered model.
        InvalidParameterError: a segment count the model does not accept.
    """
    match = re.fullmatch(r"([a-z0-9]+)-(\d+)", str(model))
    model_id = match.group(1) if match else model
    cls = model_class(model_id)
    if "segments" not in cls.option_names:
        if match:
            raise InvalidParameterError(f"model {model_id!r} has no segments, got {model!r}")
        return model_id, {}
    k = int(match.group(2)) if match else segments
    if isinstance(k, bool) or not isinstance(k, int):
        raise InvalidParameterError(f"segments must be an integer, got {k!r}")
    options = {"segments": k}
    cls(None, **options, r2=1.0)  # the model validates its own options
    return model_id, options


def _fit_name(model_id: str, options: dict[str, int]) -> str:
    k = options.get("segments")
    return model_id if k is None or k == 2 else f"{model_id}-{k}"


# -- the problem ----------------------------------------------------------------


@dataclass(frozen=True)
class _Problem:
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
    def build(cls, views: Sequence[View], image_size: tuple[int, int]) -> _Problem:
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


@dataclass(frozen=True)
class _Init:
    """Steps (i)-(iii): cv2.calibrateCamera's intrinsics, k1 k2 and poses."""

    intrinsics: Intrinsics
    distortion: FloatArray  # k1, k2 of r2r4
    rvecs: FloatArray  # (V, 3)
    tvecs: FloatArray  # (V, 3)
    rms: float


def _initialise(data: _Problem) -> _Init:
    obj = [v.object_points.astype(np.float32) for v in data.views]
    img = [v.image_points.astype(np.float32) for v in data.views]
    try:
        rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(
            obj, img, data.image_size, None, None, flags=INIT_FLAGS
        )
    except cv2.error as exc:
        raise CalibrationError(
            f"Zhang initialisation (cv2.calibrateCamera) failed: {exc.err}"
        ) from exc
    rv = np.asarray(rvecs, dtype=np.float64).reshape(-1, 3)
    tv = np.asarray(tvecs, dtype=np.float64).reshape(-1, 3)
    K = np.asarray(K, dtype=np.float64)
    if (
        not (np.isfinite(K).all() and np.isfinite(rv).all() and np.isfinite(tv).all())
        or min(K[0, 0], K[1, 1]) <= 0
    ):
        raise CalibrationError(
            "Zhang initialisation gave no finite camera: the poses are degenerate"
        )
    _check_plausible(K[0, 0], K[1, 1], data.image_size, "Zhang initialisation")
    tilts = [math.degrees(math.acos(min(1.0, abs(float(cv2.Rodrigues(r)[0][2, 2]))))) for r in rv]
    if max(tilts) < MIN_TILT_DEG:
        raise CalibrationError(
            f"degenerate poses: every board is within {max(tilts):.2f} deg of parallel to the "
            f"image plane (need one tilted by >= {MIN_TILT_DEG} deg): the focal length is not "
            "determined"
        )
    return _Init(
        Intrinsics.from_matrix(K),
        np.asarray(dist, dtype=np.float64).ravel()[:2],
        rv,
        tv,
        float(rms),
    )


# -- step (iv) --------------------------------------------------------------------


class _Refinement:
    """Residuals and sparse Jacobian of eq. (5) over the packed parameter vector.

    Layout: ``[alpha, gamma, beta, u0, v0, distortion (P), (rvec, tvec) per view]``.
    """

    def __init__(self, data: _Problem, model_id: str, options: dict[str, int]) -> None:
        self.data = data
        self.cls = model_class(model_id)
        self.model_id = model_id
        self.options = dict(options)
        self.tracks_r2 = "r2" in self.cls.option_names
        self.n_dist = len(self.cls.param_names_for(**options))
        self.n_global = N_INTRINSICS + self.n_dist
        self.n_params = self.n_global + 6 * data.n_views
        n = len(data.image_points)
        width = self.n_global + 6
        cols = np.empty((n, width), dtype=np.int64)
        cols[:, : self.n_global] = np.arange(self.n_global)
        cols[:, self.n_global :] = self.n_global + 6 * data.view_of_point[:, None] + np.arange(6)
        self._indices = np.repeat(cols, 2, axis=0).ravel()
        self._indptr = np.arange(2 * n + 1, dtype=np.int64) * width
        self._width = width
        self._X = data.object_points
        self._last_model: tuple[Any, LensModel] | None = None

    def pack(
        self, intr: Intrinsics, dist: FloatArray, rvecs: FloatArray, tvecs: FloatArray
    ) -> FloatArray:
        poses = np.concatenate([rvecs, tvecs], axis=1).ravel()
        return np.concatenate([[intr.alpha, intr.gamma, intr.beta, intr.u0, intr.v0], dist, poses])

    def unpack_poses(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        poses = x[self.n_global :].reshape(-1, 6)
        return poses[:, :3], poses[:, 3:]

    def _camera_points(
        self, x: FloatArray, derivatives: bool = False
    ) -> tuple[FloatArray, FloatArray]:
        """Camera-frame points ``(N, 3)`` and, if asked, ``d X_c / d rvec`` ``(N, 3, 3)``
        (else an empty array).

        One small matrix product per view (the views' points are contiguous).
        """
        rvecs, tvecs = self.unpack_poses(x)
        starts = self.data.starts
        X2 = self._X[:, :2]  # the target is planar: Z = 0
        cam = np.empty((len(X2), 3))
        d_rot = np.empty((len(X2) if derivatives else 0, 3, 3))
        for i, r in enumerate(rvecs):
            R, jac = cv2.Rodrigues(r)
            a, b = starts[i], starts[i + 1]
            cam[a:b] = X2[a:b] @ R[:, :2].T + tvecs[i]
            if derivatives:
                # jac[k] is d R / d rvec_k, row-major: d X_c_i / d rvec_k = sum_j dR_ij X_j
                dR = jac.reshape(3, 3, 3)[:, :, :2]  # (k, i, j)
                d_rot[a:b] = (X2[a:b] @ dR.reshape(9, 2).T).reshape(-1, 3, 3).transpose(0, 2, 1)
        return cam, d_rot

    def r2_gradient(self, x: FloatArray, view: int) -> FloatArray:
        """``(6,)`` d r2 / d pose of ``view`` (the one holding the farthest point), by
        central differences (r2 is a maximum: smooth while the farthest point stays)."""
        out = np.empty(6)
        base = self.n_global + 6 * view
        for k in range(6):
            h = 1e-6 * max(1.0, abs(float(x[base + k])))
            radii = []
            for sign in (1.0, -1.0):
                xk = x.copy()
                xk[base + k] += sign * h
                cam, _ = self._camera_points(xk)
                radii.append(float(np.max(np.hypot(cam[:, 0] / cam[:, 2], cam[:, 1] / cam[:, 2]))))
            out[k] = (radii[0] - radii[1]) / (2 * h)
        return out

    def model_at(self, x: FloatArray, xy: FloatArray) -> LensModel:
        """The lens model at parameters x (r2 from the points ``xy`` when tracked).

        The last one is kept: the optimiser asks for the residuals and then the
        Jacobian at the same point.
        """
        dist = x[N_INTRINSICS : self.n_global]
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
        cam, _ = self._camera_points(x)
        xy = cam[:, :2] / cam[:, 2:3]
        model = self.model_at(x, xy)
        xd = model.distort(xy)
        a, g, b, u0, v0 = x[:N_INTRINSICS]
        uv = np.empty_like(xd)
        uv[:, 0] = a * xd[:, 0] + g * xd[:, 1] + u0
        uv[:, 1] = b * xd[:, 1] + v0
        return uv, xy, cam, model

    def residuals(self, x: FloatArray) -> FloatArray:
        uv, _, _, _ = self.predict(x)
        return (uv - self.data.image_points).ravel()

    def jacobian(
        self, x: FloatArray, whitening: _Whitening | None = None
    ) -> scipy.sparse.csr_matrix:
        """The sparse ``(2N, n_params)`` Jacobian of :meth:`residuals`, or, given a
        whitening ``x = T z``, that of ``residuals(T z)`` with respect to z.

        Either way a row of view v has entries in the shared columns and v's six
        pose columns only, plus (models tracking r2) the six pose columns of the
        view holding the farthest point.
        """
        blocks, r2_part = self._jacobian_blocks(x)
        if whitening is not None:
            return self._whitened_jacobian(blocks, r2_part, whitening)
        n = len(blocks)
        if r2_part is None:
            return scipy.sparse.csr_matrix(
                (blocks.ravel(), self._indices, self._indptr), shape=(2 * n, self.n_params)
            )
        dense, m = r2_part  # (n, 2, 6): d residual / d pose of view m through r2
        # Every row gets six more entries, in view m's pose columns; in m's own rows
        # they repeat columns already present, and a CSR matrix sums duplicates.
        data = np.concatenate([blocks, dense], axis=2).ravel()
        indices = np.concatenate(
            [self._indices.reshape(2 * n, -1), self._pose_columns(m, 2 * n)], axis=1
        ).ravel()
        return self._csr(data, indices, self._width + 6)

    def _pose_columns(self, view: int, rows: int) -> NDArray[np.int64]:
        return np.broadcast_to(self.n_global + 6 * view + np.arange(6), (rows, 6))

    def _csr(self, data: FloatArray, indices: NDArray[np.int64], width: int) -> Any:
        rows = len(data) // width
        indptr = np.arange(rows + 1, dtype=np.int64) * width
        return scipy.sparse.csr_matrix((data, indices, indptr), shape=(rows, self.n_params))

    def _extended_rows(
        self, blocks: FloatArray, r2_part: tuple[FloatArray, int] | None, shared_view: int | None
    ) -> tuple[FloatArray, FloatArray | None, int | None]:
        """Jacobian rows in the layout of a whitening: ``(2N, S + 6)`` over
        ``[shared, own pose]`` (shared = intrinsics, distortion and, when r2 is
        tracked, the pose of ``shared_view``), and the ``(2N, 6)`` derivative by
        the pose of the current farthest-point view when that is another view."""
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

    def _whitened_jacobian(
        self, blocks: FloatArray, r2_part: tuple[FloatArray, int] | None, white: _Whitening
    ) -> Any:
        ext, other, m = self._extended_rows(blocks, r2_part, white.shared_view)
        n2 = len(ext)
        s = len(white.T_global)
        z = self._per_view_product(ext, white.row_maps)
        shared_cols = np.broadcast_to(white.shared_columns, (n2, s))
        own_cols = self._indices.reshape(n2, -1)[:, self.n_global :]
        if other is None or m is None:
            indices = np.concatenate([shared_cols, own_cols], axis=1).ravel()
            return self._csr(z.ravel(), indices, s + 6)
        z[:, :s] += other @ white.T_cross[m]
        data = np.concatenate([z, other @ white.T_views[m]], axis=1).ravel()
        indices = np.concatenate([shared_cols, own_cols, self._pose_columns(m, n2)], axis=1)
        return self._csr(data, indices.ravel(), s + 12)

    def _per_view_product(self, rows: FloatArray, maps: FloatArray) -> FloatArray:
        """``rows`` ``(2N, W)`` with the rows of view v multiplied by ``maps[v]`` ``(W, W)``."""
        counts = np.diff(self.data.starts)
        width = rows.shape[1]
        if np.all(counts == counts[0]):  # one batched product (e.g. chessboards)
            out = np.matmul(rows.reshape(len(counts), -1, width), maps)
            return out.reshape(rows.shape)
        out = np.empty_like(rows)
        starts = 2 * self.data.starts
        for v in range(self.data.n_views):
            out[starts[v] : starts[v + 1]] = rows[starts[v] : starts[v + 1]] @ maps[v]
        return out

    def _jacobian_blocks(self, x: FloatArray) -> tuple[FloatArray, tuple[FloatArray, int] | None]:
        """Per point ``(N, 2, n_global + 6)``: d residual / d (shared, own pose), and for
        models tracking r2 the ``(N, 2, 6)`` d residual / d r2 * d r2 / d pose of the
        view holding the farthest point, with that view's index."""
        cam, d_rot = self._camera_points(x, derivatives=True)
        z = cam[:, 2]
        xy = cam[:, :2] / z[:, None]
        model = self.model_at(x, xy)
        d_point, d_params = model.jacobian(xy, params=True)
        if d_params is None:  # pragma: no cover - every model returns it when asked
            raise CalibrationError(f"model {self.model_id!r} gave no parameter Jacobian")
        xd = model.distort(xy)
        a, g, b = x[0], x[1], x[2]
        n = len(xy)
        blocks = np.zeros((n, 2, self._width))
        blocks[:, 0, 0] = xd[:, 0]  # alpha
        blocks[:, 0, 1] = xd[:, 1]  # gamma
        blocks[:, 1, 2] = xd[:, 1]  # beta
        blocks[:, 0, 3] = 1.0  # u0
        blocks[:, 1, 4] = 1.0  # v0
        ng = self.n_global
        blocks[:, 0, N_INTRINSICS:ng] = a * d_params[:, 0] + g * d_params[:, 1]
        blocks[:, 1, N_INTRINSICS:ng] = b * d_params[:, 1]
        # d cam / d (rvec, t) (n, 3, 6)
        dcam = np.zeros((n, 3, 6))
        dcam[:, :, :3] = d_rot
        dcam[:, 0, 3] = dcam[:, 1, 4] = dcam[:, 2, 5] = 1.0
        # d xy / d pose (n, 2, 6) through x = X_c / Z_c, y = Y_c / Z_c
        dxy_dpose = (dcam[:, :2, :] - xy[:, :, None] * dcam[:, 2:3, :]) / z[:, None, None]
        # d uv / d xy = A2 @ d xd / d xy, with A2 = [[a, g], [0, b]]
        du = a * d_point[:, 0, :] + g * d_point[:, 1, :]  # (n, 2)
        dv = b * d_point[:, 1, :]
        blocks[:, 0, ng:] = du[:, 0, None] * dxy_dpose[:, 0] + du[:, 1, None] * dxy_dpose[:, 1]
        blocks[:, 1, ng:] = dv[:, 0, None] * dxy_dpose[:, 0] + dv[:, 1, None] * dxy_dpose[:, 1]
        A2 = np.array([[a, g], [0.0, b]])
        if not self.tracks_r2:
            return blocks, None
        # r2 = |xy_m| of the farthest point m: its derivative follows m's pose only.
        r = np.hypot(xy[:, 0], xy[:, 1])
        m = int(np.argmax(r))
        r2 = float(r[m])
        h = R2_STEP * r2
        dist = x[N_INTRINSICS : self.n_global]
        plus = self.cls(dist, r2=r2 + h, **self.options).distort(xy)
        duv_dr2 = ((plus - xd) / h) @ A2.T  # (n, 2)
        dr2_dpose = (xy[m] / r2) @ dxy_dpose[m]  # (6,)
        return blocks, (duv_dr2[:, :, None] * dr2_dpose, int(self.data.view_of_point[m]))

    def whitening(self, x: FloatArray) -> _Whitening:
        """The change of variables ``x = T z`` that makes ``J^T J`` the identity at x.

        ``J^T J`` has the arrow shape of bundle adjustment: a shared block A, a 6x6
        block C_v per view and couplings B_v. With the Schur complement
        ``S = A - sum_v B_v C_v^-1 B_v^T``, T has the blocks ``T_ss = S^(-1/2)``,
        ``T_vv = C_v^(-1/2)`` and ``T_vs = -C_v^-1 B_v^T T_ss`` (and ``T_sv = 0``), so
        a residual of view v still depends on z_s and z_v only: ``J T`` keeps the
        sparsity of J, while LSMR, whose iteration count follows the conditioning,
        needs a few iterations per step instead of dozens. For a model tracking r2
        every residual also depends on the pose of the view holding the farthest
        point (through r2), so that pose joins the shared block. The problem is the
        same least-squares problem in other coordinates.
        """
        blocks, r2_part = self._jacobian_blocks(x)
        shared_view = None if r2_part is None else r2_part[1]
        ext, _, _ = self._extended_rows(blocks, r2_part, shared_view)
        s = ext.shape[1] - 6
        V = self.data.n_views
        starts = 2 * self.data.starts
        A = ext[:, :s].T @ ext[:, :s]
        B = np.zeros((V, s, 6))
        C = np.tile(np.eye(6), (V, 1, 1))
        for v in range(V):
            if v == shared_view:
                continue  # its pose is in the shared block
            part = ext[starts[v] : starts[v + 1]]
            B[v] = part[:, :s].T @ part[:, s:]
            C[v] = part[:, s:].T @ part[:, s:]
        pairs = [_inverse_sqrt(Cv) for Cv in C]
        T_views = np.array([p[0] for p in pairs])
        inv_views = np.array([p[1] for p in pairs])
        C_inv = np.einsum("vij,vkj->vik", T_views, T_views)  # C^-1 = C^-1/2 C^-1/2
        S = A - np.einsum("vij,vjk,vlk->il", B, C_inv, B)
        T_s, inv_s = _inverse_sqrt(0.5 * (S + S.T))
        T_cross = -np.einsum("vij,vkj,kl->vil", C_inv, B, T_s)
        shared = np.arange(self.n_global)
        if shared_view is not None:
            shared = np.concatenate([shared, self.n_global + 6 * shared_view + np.arange(6)])
        return _Whitening(
            T_s, inv_s, T_views, inv_views, T_cross, shared, np.diag(A).copy(), shared_view
        )


@dataclass(frozen=True)
class _Whitening:
    """The change of variables ``x = T z`` of :meth:`_Refinement.whitening` and its inverse.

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
        """``(V, S + 6, S + 6)``: a Jacobian row of view v, ``[d/dx_s, d/dx_v]``, times
        ``[[T_ss, 0], [T_vs, T_vv]]`` is ``[d/dz_s, d/dz_v]``."""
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

    def z_from_x(self, x: FloatArray) -> FloatArray:
        zs = self.inv_global @ x[self.shared_columns]
        ng = len(x) - 6 * len(self.T_views)
        rest = x[ng:].reshape(-1, 6) - self.T_cross @ zs
        poses = np.einsum("vij,vj->vi", self.inv_views, rest)
        z = np.concatenate([x[:ng], poses.ravel()])
        z[self.shared_columns] = zs
        return z


def _inverse_sqrt(G: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``(G^(-1/2), G^(1/2))`` of a symmetric PSD matrix, eigenvalues floored at
    1e-12 of the largest (so a parameter with no effect stays put)."""
    w, V = np.linalg.eigh(G)
    w = np.maximum(w, 1e-12 * max(float(w[-1]), 1e-300))
    s = np.sqrt(w)
    return (V / s) @ V.T, (V * s) @ V.T


def _refine(
    data: _Problem, init: _Init, model_id: str, options: dict[str, int], name: str
) -> CalibrationResult:
    problem = _Refinement(data, model_id, options)
    if model_id == INIT_MODEL:
        dist0 = init.distortion  # step (iii) estimated exactly this model
    else:
        dist0 = np.array(list(problem.cls.initial_params(**options).values()), dtype=np.float64)
    x0 = problem.pack(init.intrinsics, dist0, init.rvecs, init.tvecs)
    t0 = time.perf_counter()
    sol = _solve(problem, x0)
    if not np.isfinite(sol.x).all() or sol.status < 0:
        raise CalibrationError(f"refinement of {name} failed: {sol.message}")
    std, covariance = _standard_deviations(problem, sol.x, 2.0 * float(sol.cost))
    seconds = time.perf_counter() - t0
    return replace(_result(problem, sol, std, name, seconds), covariance=covariance)


def _solve(problem: _Refinement, x0: FloatArray) -> Any:
    """least_squares in whitened variables, in two legs; ``x`` of the result is in x.

    The first leg (:data:`FIRST_LEG_NFEV` evaluations) starts at x0 with the
    whitening of x0, where LSMR's first step is nearly exact; the Hessian then
    changes most (the distortion moves away from its start), so the second leg
    re-whitens where the first ended and runs to convergence. Each leg is the
    same least-squares problem in its own coordinates; the counts of both legs
    are reported together.
    """
    white = problem.whitening(x0)
    first = _least_squares(problem, white, x0, FIRST_LEG_NFEV)
    x1 = white.x_from_z(first.x)
    white = problem.whitening(x1)
    sol = _least_squares(problem, white, x1, MAX_NFEV)
    sol.x = white.x_from_z(sol.x)
    sol.nfev += first.nfev
    sol.njev = (sol.njev or 0) + (first.njev or 0)
    return sol


def _least_squares(problem: _Refinement, white: _Whitening, x0: FloatArray, max_nfev: int) -> Any:
    return scipy.optimize.least_squares(
        lambda z: problem.residuals(white.x_from_z(z)),
        white.z_from_x(x0),
        jac=lambda z: problem.jacobian(white.x_from_z(z), white),
        method="trf",
        x_scale=1.0,
        tr_solver="lsmr",
        tr_options={
            "atol": LSMR_TOL,
            "btol": LSMR_TOL,
            "maxiter": LSMR_ITER_PER_PARAM * problem.n_params,
        },
        ftol=FTOL,
        xtol=XTOL,
        gtol=GTOL,
        max_nfev=max_nfev,
    )


def _result(
    problem: _Refinement, sol: Any, std: dict[str, float], name: str, seconds: float
) -> CalibrationResult:
    data = problem.data
    x = sol.x
    uv, xy, cam, model = problem.predict(x)
    if np.any(cam[:, 2] <= 0):
        raise CalibrationError(f"fit {name}: some target points end up behind the camera")
    residuals = data.image_points - uv
    J = float(np.sum(residuals**2))
    try:
        intr = Intrinsics(*x[:N_INTRINSICS])
    except InvalidParameterError as exc:
        raise CalibrationError(f"fit {name} gave no valid camera matrix: {exc}") from exc
    _check_plausible(intr.alpha, intr.beta, data.image_size, f"fit {name}")
    r_points = float(np.max(np.hypot(xy[:, 0], xy[:, 1])))
    _check_monotonic(model, r_points, name)
    r_corners, valid_radius, monotonic = _corner_validity(intr, model, data.image_size)
    rvecs, tvecs = problem.unpack_poses(x)
    sq = np.sum(residuals**2, axis=1)
    views = tuple(
        ViewPose(
            data.names[i],
            rvecs[i].copy(),
            tvecs[i].copy(),
            math.sqrt(float(np.mean(sq[data.starts[i] : data.starts[i + 1]]))),
        )
        for i in range(data.n_views)
    )
    convergence = Convergence(
        success=bool(sol.success),
        status=int(sol.status),
        message=str(sol.message),
        nfev=int(sol.nfev),
        njev=int(sol.njev or 0),
        optimality=float(sol.optimality),
        seconds=seconds,
    )
    return CalibrationResult(
        name=name,
        model=model,
        intrinsics=intr,
        image_size=data.image_size,
        views=views,
        residuals=residuals,
        J=J,
        std=std,
        r_points=r_points,
        r_corners=r_corners,
        valid_radius=valid_radius,
        monotonic=monotonic,
        convergence=convergence,
    )


def _check_plausible(fx: float, fy: float, image_size: tuple[int, int], stage: str) -> None:
    """Focal lengths of a real camera: similar in x and y, and not absurdly long.

    Degenerate views (boards parallel to the image plane or to each other) let
    Zhang's closed form return any camera; this is how that shows.

    Raises:
        CalibrationError: naming the focal lengths.
    """
    diagonal = math.hypot(*image_size)
    ratio = fy / fx if fx > 0 else math.inf
    if not (1.0 / MAX_ASPECT < ratio < MAX_ASPECT and max(fx, fy) < MAX_FOCAL_DIAGONALS * diagonal):
        raise CalibrationError(
            f"degenerate poses: {stage} gave an implausible camera (fx = {fx:.4g}, "
            f"fy = {fy:.4g} px for a {image_size[0]}x{image_size[1]} image); tilt the board "
            "differently between views"
        )


def _check_monotonic(model: LensModel, r_points: float, name: str) -> None:
    """A fit whose r f(r) turns over before its farthest point is a failed calibration.

    Raises:
        CalibrationError: naming the radius where r f(r) stops increasing.
    """
    r_valid = model.valid_radius(r_points)
    if r_valid < r_points:
        raise CalibrationError(
            f"fit {name} is not monotonic over its points: r f(r) stops increasing at "
            f"r = {r_valid:.4g} < {r_points:.4g} (largest point radius)"
        )


def _corner_validity(
    intr: Intrinsics, model: LensModel, image_size: tuple[int, int]
) -> tuple[float, float, bool]:
    """``(r_corners, valid_radius, monotonic to the corners)`` (model.md section 4)."""
    w, h = image_size
    corners = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [-0.5, h - 0.5], [w - 0.5, h - 0.5]])
    xy, ok = model.undistort(intr.normalized_from_pixels(corners))
    if not ok.all():
        return math.nan, float(model.valid_radius()), False
    r_corners = float(np.max(np.hypot(xy[:, 0], xy[:, 1])))
    valid = float(model.valid_radius(r_corners))
    return r_corners, valid, valid >= r_corners


def _standard_deviations(
    problem: _Refinement, x: FloatArray, J: float
) -> tuple[dict[str, float], ParameterCovariance]:
    """Standard deviations of intrinsics and distortion from ``sigma^2 (J^T J)^-1``,
    and that covariance (the profile's, for projection uncertainty).

    ``J^T J`` has the arrow shape of :meth:`_Refinement.whitening`, whose shared
    block of the inverse is the inverse Schur complement ``S^-1 = T_ss T_ss^T``:
    only small matrices are inverted, at a cost linear in the views.
    sigma^2 = J / (2N - n_params) is the residual variance per coordinate. For
    models whose r2 follows the data, r2 is a function of the pose of the view
    holding the farthest point, which is in the shared block: its row of the
    covariance is that pose's, through the gradient of r2.

    Raises:
        CalibrationError: J^T J (nearly) singular: the parameters are not determined.
    """
    white = problem.whitening(x)
    cov = white.T_global @ white.T_global.T
    # cov_ii * H_ii is the variance inflation 1 / (1 - R^2) of parameter i: how
    # nearly its column of J is a combination of the others.
    inflation = float(np.max(np.diag(cov) * white.hessian_diagonal))
    if not (np.isfinite(inflation) and inflation < 1.0 / MIN_RCOND):
        raise CalibrationError(
            "degenerate poses: the intrinsic and distortion parameters are not determined "
            f"by these views (variance inflation {inflation:.3g})"
        )
    n_rows = 2 * len(problem.data.image_points)
    dof = n_rows - problem.n_params
    sigma2 = J / dof if dof > 0 else math.nan
    ng = problem.n_global
    names = (*INTRINSIC_NAMES, *problem.cls.param_names_for(**problem.options))
    std = {
        n: float(math.sqrt(max(v, 0.0) * sigma2))
        for n, v in zip(names, np.diag(cov)[:ng], strict=True)
    }
    G = np.eye(ng, len(cov))
    if white.shared_view is not None:
        names = (*names, "r2")
        G = np.vstack(
            [G, np.concatenate([np.zeros(ng), problem.r2_gradient(x, white.shared_view)])]
        )
    hull = cv2.convexHull(problem.data.image_points.astype(np.float32)).reshape(-1, 2)
    covariance = ParameterCovariance(
        names, sigma2 * (G @ cov @ G.T), math.sqrt(sigma2), hull.astype(np.float64)
    )
    return std, covariance


# -- model="all" --------------------------------------------------------------------


def _compare(data: _Problem, progress: Progress | None) -> ModelComparison:
    init = _initialise(data)
    fits: dict[str, CalibrationResult] = {}
    failed: dict[str, str] = {}
    for i, (key, (model_id, options)) in enumerate(ALL_FITS.items()):
        if progress:
            progress(f"fit {key}", i / len(ALL_FITS))
        try:
            fits[key] = _refine(data, init, model_id, options, key)
        except CalibrationError as exc:
            if key == REFERENCE_MODEL:
                raise
            failed[key] = str(exc)
    if progress:
        progress("fit", 1.0)
    sel: Selection = select(fits, L=float(data.image_size[0]))
    closed = [
        k for k, (mid, _) in ALL_FITS.items() if k in fits and MODELS[mid].closed_form_inverse
    ]
    scored = {k: replace(f, gaic=sel.gaic[k], gmdl=sel.gmdl[k]) for k, f in fits.items()}
    selection = sel.to_dict()
    selection["auto"] = sel.winner_among(closed) if closed else sel.gaic_winner
    return ModelComparison(scored, selection, failed)
