"""What a calibration takes and gives: views, refined poses, results and their JSON.

These types are read by the points file, the report, the quality gate and the
service; none of them needs the engine that produces them (:mod:`calib.calibration.refine`,
:mod:`calib.calibration.calibrate`), so readers of results never import it.

A :class:`CalibrationResult` keeps, besides the fitted camera, every view's
corners, residuals and outlier flags (the "heavy" arrays, see
:data:`HEAVY_KEYS`), so the report and later checks never need the images
again, and the covariance of the intrinsics and lens parameters (poses
marginalised) with the noise level it is scaled by.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calib.calibration.plausible import corner_angle
from calib.calibration.verdict import FAIL, PASS, Verdict
from calib.camera import FloatArray, Intrinsics
from calib.errors import InvalidInputError
from calib.jsonsafe import finite_or_none
from calib.models import LensModel, model_from_dict
from calib.profiles.profile import ParameterCovariance, Profile

#: Keys of :meth:`CalibrationResult.to_dict` holding per-point arrays: left out
#: with ``heavy=False`` (job listings, the job JSON), kept for the report and checks.
HEAVY_KEYS = ("residuals", "image_points", "object_points", "outlier")


@dataclass(frozen=True)
class ViewPose:
    """A refined view: rotation (Rodrigues) and translation camera-from-target.

    ``rms`` is over the view's inliers; ``n_points`` counts all its points and
    ``n_outliers`` those the robust refinement rejected; ``sha256`` is the
    image's hash when the view's carried one.
    """

    name: str
    rvec: FloatArray
    tvec: FloatArray
    rms: float
    n_points: int = 0
    n_outliers: int = 0
    sha256: str | None = None

    def to_dict(self) -> dict[str, Any]:
        out = {
            "name": self.name,
            "rvec": self.rvec.tolist(),
            "tvec": self.tvec.tolist(),
            "rms": finite_or_none(self.rms),
            "n_points": self.n_points,
            "n_outliers": self.n_outliers,
        }
        if self.sha256 is not None:
            out["sha256"] = self.sha256
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ViewPose:
        return cls(
            str(data["name"]),
            np.asarray(data["rvec"], dtype=np.float64),
            np.asarray(data["tvec"], dtype=np.float64),
            _none_to_nan(data["rms"]),
            int(data.get("n_points", 0)),
            int(data.get("n_outliers", 0)),
            data.get("sha256"),
        )


@dataclass(frozen=True)
class Convergence:
    """How the refinement ended.

    Status codes and messages as scipy's least_squares
    (:mod:`calib.calibration.schur`); counts, time.
    """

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
        residuals: ``(N, 2)`` observed minus predicted pixels of every point
            (outliers included), views concatenated.
        J: sum of squared residuals over the inliers (eq. 5), px^2.
        std: standard deviations of intrinsics and distortion parameters by name.
        r_points: largest undistorted radius among the feature points.
        r_corners: undistorted radius of the farthest image corner (NaN if it has
            no pre-image inside the valid radius).
        valid_radius: largest radius up to ``r_corners`` where r f(r) increases.
        monotonic: r f(r) increases out to every image corner.
        convergence: the optimiser's report.
        gaic, gmdl: selection scores when fitted as part of a comparison.
        outlier: ``(N,)`` True for points the robust refinement rejected.
        image_points: ``(N, 2)`` the observed corners, views concatenated.
        object_points: ``(N, 3)`` their target points.
        covariance: the covariance of the intrinsics and lens parameters (and r2
            where it follows the data), poses marginalised, ``sigma^2 (J^T J)^-1``
            with sigma from the inlier residuals; fixed parameters have zero rows.
        variance_inflation: the largest ``1 / (1 - R^2)`` of a free intrinsic or
            lens parameter in ``J^T J``: how nearly the data leaves one undetermined.
        fixed: names of parameters held fixed (``gamma``; ``beta`` tied to alpha;
            ``u0``, ``v0``).
        usable: False for a fit that folds inside its own points (kept in
            comparisons with its J); ``unusable_reason`` says why.
        verdict: the quality gate's verdict (:mod:`calib.calibration.gate`), when assessed.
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
    outlier: NDArray[np.bool_] | None = None
    image_points: FloatArray | None = None
    object_points: FloatArray | None = None
    covariance: ParameterCovariance | None = None
    variance_inflation: float = math.nan
    fixed: tuple[str, ...] = ()
    usable: bool = True
    unusable_reason: str | None = None
    verdict: Verdict | None = None

    @property
    def outlier_mask(self) -> NDArray[np.bool_]:
        """``(N,)`` outlier flags (all False when none were rejected)."""
        if self.outlier is None:
            return np.zeros(len(self.residuals), dtype=bool)
        return self.outlier

    @property
    def N(self) -> int:
        """Points used by the fit (the inliers)."""
        return int(len(self.residuals) - self.n_outliers)

    @property
    def n_outliers(self) -> int:
        return int(np.count_nonzero(self.outlier_mask))

    @property
    def p(self) -> int:
        """Distortion degrees of freedom (model.md section 6)."""
        return len(self.model.param_names)

    @property
    def rms(self) -> float:
        """RMS over the inliers (the points the fit used), px."""
        return math.sqrt(self.J / self.N)

    @property
    def rms_all(self) -> float:
        """RMS over every point, outliers included, px."""
        return math.sqrt(float(np.mean(np.sum(self.residuals**2, axis=1))))

    @property
    def sigma(self) -> float:
        """The noise per image coordinate from the inlier residuals, px (NaN if unknown)."""
        return math.nan if self.covariance is None else self.covariance.sigma_px

    @property
    def view_starts(self) -> NDArray[np.int64]:
        """``(V + 1,)`` offsets of each view's points in the concatenated arrays."""
        counts = [v.n_points for v in self.views]
        return np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)

    @property
    def outliers(self) -> list[dict[str, Any]]:
        """``[{"view": name, "index": k, "residual": px}]``, k into that view's points."""
        out: list[dict[str, Any]] = []
        if self.n_outliers == 0:
            return out
        starts = self.view_starts
        norms = np.hypot(self.residuals[:, 0], self.residuals[:, 1])
        for i in np.flatnonzero(self.outlier_mask):
            v = int(np.searchsorted(starts, i, side="right") - 1)
            out.append(
                {
                    "view": self.views[v].name,
                    "index": int(i - starts[v]),
                    "residual": float(norms[i]),
                }
            )
        return out

    @property
    def r2(self) -> float | None:
        value = self.model.options.get("r2")
        return None if value is None else float(value)

    @property
    def per_view_rms(self) -> dict[str, float]:
        return {v.name: v.rms for v in self.views}

    def quality_figures(self) -> dict[str, Any]:
        """The figures every summary of this fit shows (profile quality, job JSON, report)."""
        out: dict[str, Any] = {
            "rms": self.rms,
            "rms_all": self.rms_all,
            "n_outliers": self.n_outliers,
            "outliers": self.outliers,
            "sigma": finite_or_none(self.sigma),
            "variance_inflation": finite_or_none(self.variance_inflation),
            "fixed": list(self.fixed),
            "usable": self.usable,
        }
        if self.unusable_reason is not None:
            out["unusable_reason"] = self.unusable_reason
        if self.verdict is not None:
            out["verdict"] = self.verdict.to_dict()
        return out

    def to_dict(self, residuals: bool = True) -> dict[str, Any]:
        """JSON-ready dict; :meth:`from_dict` reads it back.

        Args:
            residuals: include the per-point arrays of :data:`HEAVY_KEYS`.
        """
        out: dict[str, Any] = {
            "name": self.name,
            **self.model.to_dict(),
            "intrinsics": self.intrinsics.to_dict(),
            "image_size": list(self.image_size),
            "N": self.N,
            "N_all": len(self.residuals),
            "p": self.p,
            "J": self.J,
            **self.quality_figures(),
            "gaic": self.gaic,
            "gmdl": self.gmdl,
            **self.field_figures(),
            "views": [v.to_dict() for v in self.views],
            "convergence": self.convergence.to_dict(),
        }
        if self.covariance is not None:
            out["covariance"] = self.covariance.to_dict()
        if self.r2 is not None:
            out["r2"] = self.r2
        if residuals:
            out["residuals"] = self.residuals.tolist()
            out["outlier"] = self.outlier_mask.tolist()
            if self.image_points is not None:
                out["image_points"] = self.image_points.tolist()
            if self.object_points is not None:
                out["object_points"] = self.object_points.tolist()
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> CalibrationResult:
        """Inverse of :meth:`to_dict` (with residuals).

        Raises:
            InvalidInputError: a field missing or malformed.
        """
        try:
            views = tuple(ViewPose.from_dict(v) for v in data["views"])
            residuals = np.asarray(data["residuals"], dtype=np.float64).reshape(-1, 2)
            if all(v.n_points == 0 for v in views) and views:
                # written before views counted their points: equal shares
                share = len(residuals) // len(views)
                views = tuple(ViewPose(v.name, v.rvec, v.tvec, v.rms, share, 0) for v in views)
            cov = data.get("covariance")
            return cls(
                name=str(data["name"]),
                model=model_from_dict(data),
                intrinsics=Intrinsics.from_dict(data["intrinsics"]),
                image_size=(int(data["image_size"][0]), int(data["image_size"][1])),
                views=views,
                residuals=residuals,
                J=float(data["J"]),
                std={str(k): _none_to_nan(v) for k, v in data["std"].items()},
                r_points=float(data["r_points"]),
                r_corners=_none_to_nan(data["r_corners"]),
                valid_radius=_none_to_nan(data["valid_radius"]),
                monotonic=bool(data["monotonic"]),
                convergence=Convergence(**data["convergence"]),
                gaic=data.get("gaic"),
                gmdl=data.get("gmdl"),
                outlier=_optional_array(data.get("outlier"), bool, (-1,)),
                image_points=_optional_array(data.get("image_points"), np.float64, (-1, 2)),
                object_points=_optional_array(data.get("object_points"), np.float64, (-1, 3)),
                covariance=None if cov is None else ParameterCovariance.from_dict(cov),
                variance_inflation=_none_to_nan(data.get("variance_inflation")),
                fixed=tuple(str(f) for f in data.get("fixed", ())),
                usable=bool(data.get("usable", True)),
                unusable_reason=data.get("unusable_reason"),
                verdict=None if data.get("verdict") is None else Verdict.from_dict(data["verdict"]),
            )
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            raise InvalidInputError(f"malformed calibration result: {exc!r}") from exc

    def field_figures(self) -> dict[str, Any]:
        """The parameters' std and the field the fit is valid over and the corners covered."""
        return {
            "std": {k: finite_or_none(v) for k, v in self.std.items()},
            "r_points": self.r_points,
            # the field the corners covered, as angles from the axis (degrees): the
            # farthest point's and the image corners' (through the lens's rays)
            "points_angle_deg": math.degrees(math.atan(self.r_points)),
            "corners_angle_deg": finite_or_none(
                math.degrees(corner_angle(self.intrinsics, self.model, self.image_size))
            ),
            "r_corners": finite_or_none(self.r_corners),
            "valid_radius": finite_or_none(self.valid_radius),
            "monotonic": self.monotonic,
        }

    def to_profile(self) -> Profile:
        """The profile the maps and the service use, with the quality figures."""
        quality = {
            "fit": self.name,
            **self.quality_figures(),
            "J": self.J,
            "N": self.N,
            "p": self.p,
            "per_view_rms": self.per_view_rms,
            **self.field_figures(),
            "converged": self.convergence.success,
        }
        if self.gaic is not None:
            quality["gaic"] = self.gaic
            quality["gmdl"] = self.gmdl
        return Profile(self.intrinsics, self.model, self.image_size, quality, self.covariance)


@dataclass(frozen=True)
class ModelComparison:
    """Every model of ``model="all"`` fitted on the same correspondences.

    ``fits`` holds every model that produced a fit, usable or not (a fit that
    folds inside its points stays with its J, ``usable`` False); ``failed`` the
    models that produced none, with the reason.
    """

    fits: dict[str, CalibrationResult]
    selection: dict[str, Any]
    failed: dict[str, str] = field(default_factory=dict)

    @property
    def best(self) -> CalibrationResult:
        """The ``auto`` choice: the GAIC winner among usable models with a closed-form inverse."""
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


@dataclass(frozen=True)
class Outcome:
    """What a calibration gives whoever publishes it: the chosen fit and its verdict.

    The one rule of the CLI and the service's jobs: the chosen fit is the result
    itself or a comparison's ``auto`` choice; a fit the quality gate failed is
    rejected (kept for inspection, never published unless forced).
    """

    fit: CalibrationResult
    verdict: Verdict

    @property
    def rejected(self) -> bool:
        """The quality gate failed the chosen fit."""
        return self.verdict.status == FAIL

    def verdict_record(self) -> dict[str, Any]:
        """The verdict as it is stored and printed: ``{"fit": name, "status": .., "reasons": ..}``."""
        return {"fit": self.fit.name, **self.verdict.to_dict()}


def outcome(result: CalibrationResult | ModelComparison) -> Outcome:
    """The :class:`Outcome` of a fit or a comparison (a fit never assessed counts as passed)."""
    fit = result.best if isinstance(result, ModelComparison) else result
    return Outcome(fit, fit.verdict or Verdict(PASS))


def result_from_dict(data: Any) -> CalibrationResult | ModelComparison:
    """A fit's or a comparison's JSON read back by its shape: the one place that tells them apart.

    Raises:
        InvalidInputError: not the JSON of either.
    """
    if not isinstance(data, dict):
        raise InvalidInputError(
            f"a calibration result must be a JSON object, got {type(data).__name__}"
        )
    return (ModelComparison if "fits" in data else CalibrationResult).from_dict(data)


def without_arrays(data: dict[str, Any]) -> dict[str, Any]:
    """A copy of a result's or comparison's JSON without the :data:`HEAVY_KEYS`."""
    out = {k: v for k, v in data.items() if k not in HEAVY_KEYS}
    if isinstance(data.get("fits"), dict):
        out["fits"] = {k: without_arrays(v) for k, v in data["fits"].items()}
    return out


def _none_to_nan(value: float | None) -> float:
    return math.nan if value is None else float(value)


def _optional_array(value: Any, dtype: Any, shape: tuple[int, ...]) -> Any:
    return None if value is None else np.asarray(value, dtype=dtype).reshape(shape)
