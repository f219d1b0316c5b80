"""Zhang's planar calibration with a robust full-scale refinement of every lens model.

The orchestration: steps (i)-(iii) of Zhang's method (homographies,
closed-form intrinsics and extrinsics, a first distortion estimate) come from
``cv2.calibrateCamera`` with the ``r2r4`` model (no tangential terms, k3
fixed); step (iv), the refinement of every parameter together, is
:mod:`calib.calibration.refine`. Around it this module runs

* the robust refinement: fit, flag the corners whose residual exceeds k robust
  sigmas (:mod:`calib.calibration.outliers`), refit on the others, until the set settles;
* the K-segment starts: a ``piecewise-K`` fit also starts from the
  least-squares projection of each smaller fit's f(r) onto its own spline
  space and keeps the best, so more segments never end worse than a smaller
  K whose space they contain;
* the comparison of ``model="all"`` (each model's robust fit sets aside its own
  outliers; GAIC and GMDL compare their J over the corners every fit kept, so
  they compare the same points);
* the result (:mod:`calib.calibration.results`) and its checks.

The model keys are :mod:`calib.models.keys`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Collection, Sequence
from dataclasses import dataclass, replace
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from calib.calibration.covariance import covariance
from calib.calibration.gate import QualityPolicy, assess
from calib.calibration.outliers import OutlierPolicy, flag_outliers
from calib.calibration.plausible import (
    beyond_right_angle,
    check_plausible,
    corner_angle,
    corner_validity,
    folding_reason,
)
from calib.calibration.refine import (
    MAX_NFEV,
    MIN_POINTS_PER_VIEW,
    N_INTRINSICS,
    Problem,
    Refinement,
    cv2_fix_flags,
    fixed_parameter_names,
    parse_fix,
    solve,
)
from calib.calibration.results import CalibrationResult, Convergence, ModelComparison, ViewPose
from calib.calibration.schur import DAMPING_WARM
from calib.calibration.selection import REFERENCE_MODEL, Selection, select
from calib.calibration.starts import (
    AngularStart,
    angular_start,
    projected_start,
    span_options,
    start_parameters,
)
from calib.calibration.verdict import FAIL, PASS
from calib.camera import FloatArray, Intrinsics
from calib.errors import CalibrationError, InvalidParameterError
from calib.models import MODELS
from calib.models.base import RadialModel
from calib.models.keys import ALL_FITS, DEFAULT_MODEL, FitSpec, parse_model_key
from calib.opencv_errors import describe
from calib.progress import Progress
from calib.projections import ANGULAR
from calib.targets.base import Detection, Target
from calib.targets.views import ImageSource, View, detect_with_digests, views_from_detections

#: The model of steps (i)-(iii) (cv2.calibrateCamera with k1, k2 only).
INIT_MODEL = REFERENCE_MODEL


INIT_FLAGS = cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST


#: Views whose board normal is within this angle of the optical axis carry no
#: focal-length information; if every view is, the problem is degenerate.
MIN_TILT_DEG = 2.0


#: Evaluations of a refit of the robust refinement while its outlier set still
#: changes: the start and one Gauss-Newton step (on OpenCV's boards J is then
#: within 2e-5 of the refit's optimum, enough to judge the corners again). The
#: refit of a set that no longer changes runs to convergence and is judged once
#: more, so this cut changes the work, not the result.
ROUND_NFEV = 2


def calibrate(
    views: Sequence[View],
    image_size: tuple[int, int],
    model: str = DEFAULT_MODEL,
    *,
    segments: int | None = None,
    progress: Progress | None = None,
    fix: str | Collection[str] | None = None,
    outlier_rejection: bool = True,
    outlier_policy: OutlierPolicy | None = None,
    max_nfev: int = MAX_NFEV,
    quality: QualityPolicy | None = None,
) -> CalibrationResult | ModelComparison:
    """Calibrate a camera from planar-target correspondences.

    Args:
        views: at least 3 views, each with >= 4 points of a planar target (Z = 0).
        image_size: ``(width, height)`` of the images.
        model: a model key (:func:`calib.models.keys.parse_model_key`): a key of
            :data:`calib.models.MODELS`, ``"piecewise-K"``, ``"all"`` (every model of
            :data:`ALL_FITS`) or ``"auto"`` (the same comparison; its ``best`` is
            the GAIC winner among usable models with a closed-form inverse; the
            angular ones compete only when the image corners are at least
            ``quality.wide_field_deg`` off the axis, the selection's ``auto_field``
            says which).
        segments: K for a model with segments (default :data:`calib.models.keys.DEFAULT_SEGMENTS`).
        progress: called with ``(stage, fraction done)``.
        fix: parameters to hold, as ``"skew,aspect,principal-point"`` or a
            collection of those names (:data:`calib.calibration.refine.FIX_NAMES`); default
            none (skew free, as in the seed).
        outlier_rejection: reject corners whose residual exceeds k robust sigmas
            and refit (:mod:`calib.calibration.outliers`); on by default.
        outlier_policy: its thresholds (default :class:`calib.calibration.outliers.OutlierPolicy`).
        max_nfev: cap on residual evaluations of each refinement.
        quality: the thresholds of the quality gate (default
            :class:`calib.calibration.gate.QualityPolicy`); every fit gets its ``verdict``.

    Returns:
        A :class:`CalibrationResult`, or a :class:`ModelComparison` for
        ``"all"`` and ``"auto"`` (whose ``best`` prefers a fit the gate does not fail).

    Raises:
        CalibrationError: fewer than 3 usable views, degenerate poses (all
            boards parallel to the image plane, too few points), a fit that is
            not monotonic over the radius its points cover.
        InvalidInputError: malformed correspondences or image size.
        InvalidParameterError: a malformed model key or fix flag.
        UnknownModelError: unknown model.

    Example:
        >>> from calib.simulate import virtual_camera
        >>> cam = virtual_camera(1)
        >>> fit = calibrate(cam.views(), cam.image_size, "r2r4")
        >>> round(fit.intrinsics.alpha, 6)
        200.0
    """
    spec = parse_model_key(model, segments)
    flags = parse_fix(fix)
    if isinstance(max_nfev, bool) or not isinstance(max_nfev, int) or max_nfev < 1:
        raise InvalidParameterError(f"max_nfev must be a positive integer, got {max_nfev!r}")
    data = Problem.build(views, image_size)
    run = Run(
        data,
        flags,
        outlier_policy or OutlierPolicy(),
        outlier_rejection,
        max_nfev,
        quality or QualityPolicy(),
    )
    if isinstance(spec, str):
        return run.compare(progress)
    if progress:
        progress(f"fit {spec.key}", 0.0)
    result = run.single(spec)
    if progress:
        progress(f"fit {spec.key}", 1.0)
    return result


def calibrate_images(
    images: Sequence[tuple[str, ImageSource]],
    target: Target,
    model: str = DEFAULT_MODEL,
    *,
    segments: int | None = None,
    progress: Progress | None = None,
    workers: int | None = None,
    **options: Any,
) -> tuple[list[Detection], CalibrationResult | ModelComparison]:
    """Detect the target in every image and calibrate on those where it was found.

    Args:
        images: ``(name, image)`` pairs, grayscale ``(H, W)`` or BGR, or ``(name,
            decode)`` with a call that decodes it when its turn comes
            (:func:`calib.targets.views.detect_images`: on every core, a few
            images decoded at a time).
        target: the target (:func:`calib.targets.make_target`).
        model: as for :func:`calibrate`.
        segments: as for :func:`calibrate`.
        **options: the other keywords of :func:`calibrate` (fix, outlier_rejection, ...).
        progress: called with ``("detect NAME", fraction)`` per image, then by the fit.
        workers: images detected at once (default: one per core).

    Returns:
        ``(detections, result)``; rejected images keep their reason in ``detections``.

    Raises:
        InvalidInputError: images of different sizes, no images.
        CalibrationError: fewer than 3 images with the target found (their reasons listed).
    """
    found = detect_with_digests(images, target, progress, workers=workers)
    detections = [d for d, _ in found]
    views, size = views_from_detections(detections, target)
    # each view carries its image's hash: the quality gate names copies of one image
    hashes = [digest for d, digest in found if d.corners is not None]
    views = [replace(v, sha256=h) for v, h in zip(views, hashes, strict=True)]
    return detections, calibrate(
        views, size, model, segments=segments, progress=progress, **options
    )


@dataclass(frozen=True)
class _Init:
    """Steps (i)-(iii): cv2.calibrateCamera's intrinsics, k1 k2 and poses."""

    intrinsics: Intrinsics
    distortion: FloatArray  # k1, k2 of r2r4
    rvecs: FloatArray  # (V, 3)
    tvecs: FloatArray  # (V, 3)
    rms: float


def _initialise(data: Problem, fix: frozenset[str]) -> _Init:
    obj = [v.object_points.astype(np.float32) for v in data.views]
    img = [v.image_points.astype(np.float32) for v in data.views]
    w, h = data.image_size
    K0 = np.array([[1.0, 0, (w - 1) / 2], [0, 1.0, (h - 1) / 2], [0, 0, 1]])
    try:
        rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(
            obj, img, data.image_size, K0, None, flags=INIT_FLAGS | cv2_fix_flags(fix)
        )
    except cv2.error as exc:
        raise CalibrationError(
            f"Zhang initialisation (cv2.calibrateCamera) failed: {describe(exc)}"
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
    check_plausible(K[0, 0], K[1, 1], data.image_size, "Zhang initialisation")
    tilts = [math.degrees(math.acos(min(1.0, abs(float(cv2.Rodrigues(r)[0][2, 2]))))) for r in rv]
    if max(tilts) < MIN_TILT_DEG:
        raise CalibrationError(
            f"degenerate poses: every board is within {max(tilts):.2f} deg of parallel to the "
            f"image plane (need one tilted by >= {MIN_TILT_DEG} deg): the focal length is not "
            "determined"
        )
    if "principal-point" in fix:  # exactly the centre the refinement holds
        K[0, 2], K[1, 2] = (w - 1) / 2, (h - 1) / 2
    if "aspect" in fix:
        K[1, 1] = K[0, 0]
    return _Init(
        Intrinsics.from_matrix(K),
        np.asarray(dist, dtype=np.float64).ravel()[:2],
        rv,
        tv,
        float(rms),
    )


@dataclass
class _Solved:
    """One finished refinement: its problem (with the inlier weights) and solution."""

    problem: Refinement
    sol: Any
    J: float
    nfev: int
    njev: int
    seconds: float


class Run:
    """The fits of one call of :func:`calibrate` on the same correspondences."""

    def __init__(
        self,
        data: Problem,
        fix: frozenset[str],
        policy: OutlierPolicy,
        robust: bool,
        max_nfev: int,
        quality: QualityPolicy | None = None,
    ) -> None:
        self.data = data
        self.quality = quality or QualityPolicy()
        self.fix = fix
        self.policy = policy
        self.robust = robust
        self.max_nfev = max_nfev
        self.init = _initialise(data, fix)
        self._angular: AngularStart | None = None

    @property
    def angular(self) -> AngularStart:
        """The start of the angular fits (:mod:`calib.calibration.angular_start`), made once."""
        if self._angular is None:
            init = self.init
            zhang = (init.intrinsics, init.rvecs, init.tvecs)
            self._angular = angular_start(self.data, zhang, self.fix)
        return self._angular

    def _options(self, spec: FitSpec) -> dict[str, Any]:
        """The fit's model options: ``theta2`` of an angular model from its start."""
        cls = MODELS[spec.model_id]
        if cls.projection == ANGULAR:
            return span_options(cls, spec.options, self.angular)
        return dict(spec.options)

    def _x0(self, problem: Refinement) -> FloatArray:
        init = self.init
        if problem.cls.projection == ANGULAR:
            start = self.angular
            dist = start_parameters(problem.cls, problem.options, start)
            return problem.pack(start.intrinsics, dist, start.rvecs, start.tvecs)
        if problem.model_id == INIT_MODEL:
            dist0 = init.distortion  # step (iii) estimated exactly this model
        else:
            dist0 = np.array(
                list(problem.cls.initial_params(**problem.options).values()), dtype=np.float64
            )
        return problem.pack(init.intrinsics, dist0, init.rvecs, init.tvecs)

    def _solve(self, problem: Refinement, x0: FloatArray, name: str) -> _Solved:
        t0 = time.perf_counter()
        sol = solve(problem, x0, self.max_nfev)
        if not np.isfinite(sol.x).all() or sol.status < 0:
            raise CalibrationError(f"refinement of {name} failed: {sol.message}")
        J = float(np.sum(problem.residuals(sol.x) ** 2))
        return _Solved(problem, sol, J, int(sol.nfev), int(sol.njev or 0), time.perf_counter() - t0)

    def fit(
        self,
        spec: FitSpec,
        inliers: NDArray[np.bool_] | None,
        starts: Sequence[_Solved] = (),
    ) -> _Solved:
        """Refine ``spec``; rejecting outliers when ``inliers`` is None and rejection is on.

        ``starts`` are smaller fits whose f(r), projected onto this model's
        space, are further starting points (on the same inliers); the lowest J wins.
        """
        problem = Refinement(self.data, spec.model_id, self._options(spec), self.fix, inliers)
        best = self._solve(problem, self._x0(problem), spec.key)
        if inliers is None and self.robust:
            best = self._reject(best, spec.key)
        return self._best_start(best, spec, starts)

    def _best_start(self, best: _Solved, spec: FitSpec, starts: Sequence[_Solved]) -> _Solved:
        """``best`` or a refit from a projected smaller fit, whichever ends lower.

        The counts and time of every try are added up.
        """
        nfev, njev, seconds = best.nfev, best.njev, best.seconds
        inliers = best.problem.weights > 0
        for other in starts:
            trial = Refinement(self.data, spec.model_id, self._options(spec), self.fix, inliers)
            x0 = projected_start(trial, other.problem, other.sol.x)
            if x0 is None:
                continue
            candidate = self._solve(trial, x0, spec.key)
            nfev, njev, seconds = (
                nfev + candidate.nfev,
                njev + candidate.njev,
                seconds + candidate.seconds,
            )
            if candidate.J < best.J:
                best = candidate
        best.nfev, best.njev, best.seconds = nfev, njev, seconds
        return best

    def _reject(self, solved: _Solved, name: str) -> _Solved:
        """Fit, flag, refit until the outlier set settles (at most ``max_rounds`` refits).

        A refit starts at the last solution, near the new optimum: warm-started
        Gauss-Newton steps (:func:`calib.calibration.refine.solve` with :data:`DAMPING_WARM`)
        reach it in a few evaluations. While the set still changes, a refit stops
        after :data:`ROUND_NFEV` evaluations (enough to judge the corners again);
        once the set is the same twice, the last refit runs to convergence. Each
        refit has ``max_nfev`` evaluations, as every refinement; the convergence
        reported is the last refit's. A first fit that did not converge is not
        judged (its residuals are not those of an optimum).
        """
        problem, sol = solved.problem, solved.sol
        if not sol.success:
            return solved
        current = np.zeros(len(self.data.image_points), dtype=bool)
        nfev, njev = solved.nfev, solved.njev
        t0 = time.perf_counter()
        rounds, converged = 0, True
        while True:  # at most max_rounds refits and as many finishing ones
            uv, _, _, _ = problem.predict(sol.x)
            flagged = flag_outliers(
                self.data.image_points - uv,
                self.data.starts,
                self.policy,
                MIN_POINTS_PER_VIEW,
                self.data.object_points,
            )
            if np.array_equal(flagged, current) or rounds == self.policy.max_rounds:
                if converged:
                    break  # judged at the optimum of its own inliers: settled
                budget = self.max_nfev  # finish the last refit
            else:
                current = flagged
                problem.set_inliers(~flagged)
                rounds += 1
                budget = min(ROUND_NFEV, self.max_nfev)
            sol = solve(problem, sol.x, budget, DAMPING_WARM)
            nfev, njev = nfev + int(sol.nfev), njev + int(sol.njev)
            converged = bool(sol.success)
            if not converged and budget == self.max_nfev:
                break  # out of evaluations: reported as not converged
        return _Solved(
            problem,
            sol,
            float(np.sum(problem.residuals(sol.x) ** 2)),
            nfev,
            njev,
            solved.seconds + time.perf_counter() - t0,
        )

    def single(self, spec: FitSpec) -> CalibrationResult:
        """One model, robust.

        A piecewise-K fit also starts from the smaller fits whose spline space its
        own contains (r1r2 is K = 1; K' dividing K); an angular fit (piecewise-theta)
        starts from the angular start alone.
        """
        first = self.fit(spec, None)
        k = spec.options.get("segments")
        if k is not None and k >= 2 and issubclass(MODELS[spec.model_id], RadialModel):
            inliers = first.problem.weights > 0
            smaller = [self.fit(FitSpec("r1r2", {}), inliers)]
            smaller += [
                self.fit(FitSpec(spec.model_id, {"segments": j}), inliers)
                for j in range(2, k)
                if k % j == 0
            ]
            first = self._best_start(first, spec, smaller)
        return self.result(first, spec.key)

    def compare(self, progress: Progress | None) -> ModelComparison:
        """Every fit of :data:`ALL_FITS`, each robust on its own (its own outliers).

        The selection compares J over the corners that every fit kept (the same N).
        """
        specs = {key: FitSpec(mid, dict(opts)) for key, (mid, opts) in ALL_FITS.items()}
        if progress:
            progress(f"fit {REFERENCE_MODEL}", 0.0)
        reference = self.fit(specs[REFERENCE_MODEL], None)
        solved: dict[str, _Solved] = {REFERENCE_MODEL: reference}
        fits: dict[str, CalibrationResult] = {}
        failed: dict[str, str] = {}
        for i, (key, spec) in enumerate(specs.items()):
            if progress:
                progress(f"fit {key}", i / len(specs))
            try:
                if key not in solved:
                    starts = [  # smaller spline spaces of the same projection
                        s
                        for k, s in solved.items()
                        if 1 <= _segments_of(s.problem) < spec.options.get("segments", 0)
                        and s.problem.cls.projection == MODELS[spec.model_id].projection
                    ]
                    solved[key] = self.fit(spec, None, starts)
                fits[key] = self.result(solved[key], key, strict=False)
            except CalibrationError as exc:
                if key == REFERENCE_MODEL:
                    raise
                failed[key] = str(exc)
        if progress:
            progress("fit", 1.0)
        sel: Selection = select(_on_common_inliers(fits), L=float(self.data.image_size[0]))
        closed = [
            k
            for k, (mid, _) in ALL_FITS.items()
            if k in fits and MODELS[mid].closed_form_inverse and fits[k].usable
        ]
        usable = [k for k in fits if fits[k].usable]
        passing = [k for k in closed if _status(fits[k]) != FAIL]
        scored = {k: replace(f, gaic=sel.gaic[k], gmdl=sel.gmdl[k]) for k, f in fits.items()}
        selection = sel.to_dict()
        keys, why = _auto_field(fits, passing or closed or usable or list(fits), self.quality)
        selection["auto"], selection["auto_field"] = sel.winner_among(keys), why
        return ModelComparison(scored, selection, failed)

    def result(self, solved: _Solved, name: str, strict: bool = True) -> CalibrationResult:
        """The result of a fit.

        A fit folding inside its points raises when ``strict``, else it is kept
        with ``usable`` False.
        """
        problem, sol, data = solved.problem, solved.sol, self.data
        x = sol.x
        uv, xy, cam, model = problem.predict(x)
        if np.any(cam[:, 2] <= 0):
            raise CalibrationError(
                f"fit {name}: some target points end up at or beyond 90 degrees from the optical "
                "axis (behind the camera): the refinement works on their perspective coordinates"
            )
        residuals = data.image_points - uv
        inliers = problem.weights > 0
        sq = np.sum(residuals**2, axis=1)
        J = float(np.sum(sq[inliers]))
        full = problem.full_globals(x)
        try:
            intr = Intrinsics(*full[:N_INTRINSICS])
        except InvalidParameterError as exc:
            raise CalibrationError(f"fit {name} gave no valid camera matrix: {exc}") from exc
        # An implausible camera from a finished fit is the quality gate's to judge
        # (focal, aspect, skew...): the job keeps it for inspection, rejected.
        far = beyond_right_angle(intr, model, data.image_points, name)
        if far is not None:
            raise CalibrationError(far)
        r_points = float(np.max(np.hypot(xy[:, 0], xy[:, 1])))
        folding = folding_reason(model, r_points, name)
        if folding is not None and strict:
            raise CalibrationError(folding)
        r_corners, valid_radius, monotonic = corner_validity(intr, model, data.image_size)
        cov = covariance(problem, x, J)
        rvecs, tvecs = problem.unpack_poses(x)
        views = []
        for i in range(data.n_views):
            a, b = data.starts[i], data.starts[i + 1]
            keep = inliers[a:b]
            views.append(
                ViewPose(
                    data.names[i],
                    rvecs[i].copy(),
                    tvecs[i].copy(),
                    math.sqrt(float(np.mean(sq[a:b][keep]))) if keep.any() else math.nan,
                    int(b - a),
                    int(np.count_nonzero(~keep)),
                    data.views[i].sha256,
                )
            )
        convergence = Convergence(
            success=bool(sol.success),
            status=int(sol.status),
            message=str(sol.message),
            nfev=solved.nfev,
            njev=solved.njev,
            optimality=float(sol.optimality),
            seconds=solved.seconds,
        )
        result = CalibrationResult(
            name=name,
            model=model,
            intrinsics=intr,
            image_size=data.image_size,
            views=tuple(views),
            residuals=residuals,
            J=J,
            std=cov.std,
            r_points=r_points,
            r_corners=r_corners,
            valid_radius=valid_radius,
            monotonic=monotonic,
            convergence=convergence,
            outlier=~inliers,
            image_points=data.image_points.copy(),
            object_points=data.object_points.copy(),
            covariance=cov.parameters,
            variance_inflation=cov.inflation,
            fixed=fixed_parameter_names(self.fix),
            usable=folding is None,
            unusable_reason=folding,
        )
        return replace(result, verdict=assess(result, self.quality))


@dataclass(frozen=True)
class _Common:
    """A fit's J over the corners every compared fit kept (what selection compares)."""

    J: float
    N: int
    p: int


def _on_common_inliers(fits: dict[str, CalibrationResult]) -> dict[str, _Common]:
    """Each fit's residual over the corners no fit rejected (model.md section 6: one N)."""
    kept = np.logical_and.reduce(
        [
            np.ones(len(f.residuals), bool) if f.outlier is None else ~f.outlier
            for f in fits.values()
        ]
    )
    return {
        k: _Common(float(np.sum(np.asarray(f.residuals)[kept] ** 2)), int(kept.sum()), f.p)
        for k, f in fits.items()
    }


def _auto_field(
    fits: dict[str, CalibrationResult], keys: list[str], quality: QualityPolicy
) -> tuple[list[str], str]:
    """The candidates of ``auto`` and why: angular models compete on a wide lens only.

    Where the image corners lie less than ``quality.wide_field_deg`` off the axis
    (through the first angular candidate), a perspective model holds the whole
    field and the two families fit alike (within GAIC's noise on OpenCV's boards),
    so ``auto`` keeps to the radial models, which OpenCV and ROS read as they are.
    """
    angular = [k for k in keys if fits[k].model.projection == ANGULAR]
    if not angular or len(angular) == len(keys):
        return keys, "every candidate is of one projection"
    first = fits[angular[0]]
    theta = math.degrees(corner_angle(first.intrinsics, first.model, first.image_size))
    wide = quality.wide_field_deg
    if not theta < wide:  # NaN (a corner with no ray) counts as wide
        return keys, f"wide lens: image corners {theta:.1f} deg off the axis (>= {wide:g})"
    radial = [k for k in keys if k not in angular]
    return radial, (
        f"image corners {theta:.1f} deg off the axis (< {wide:g}): a perspective model holds "
        "the field; the angular fits are scored, not chosen"
    )


def _status(fit: CalibrationResult) -> str:
    return PASS if fit.verdict is None else fit.verdict.status


def _segments_of(problem: Refinement) -> int:
    """K of a fit's spline space (r1r2 is one quadratic: K = 1; 0 for no spline)."""
    if problem.model_id == "r1r2":
        return 1
    return int(problem.options.get("segments", 0))
