"""Calibration (issue 3): refinement time vs cv2.calibrateCamera, and every model's fit.

Timing: OpenCV's 13 left sample chessboards (9x6, corners by calib.targets.base).
``cv2.calibrateCamera`` with the r2r4 model (k3 fixed, no tangential terms)
against our step (iv) -- the full refinement of every parameter of each model
from the same initial estimate -- and against our whole ``calibrate`` call
(which includes that cv2.calibrateCamera run as steps i-iii). The methods take
turns in one run (bench.timing), so load on the shared machine hits them alike.

Fit tables: Zhang's data (Model.txt + data1-5.txt) and the OpenCV chessboards,
every model on the same correspondences, with GAIC and GMDL (model.md section 6).
Then the seed's virtual-camera experiment (model.md section 7).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

from bench.timing import interleaved_medians
from calib.calibration import CalibrationResult, ModelComparison, calibrate
from calib.calibration.calibrate import INIT_FLAGS, Run
from calib.calibration.outliers import OutlierPolicy
from calib.calibration.refine import Problem
from calib.models.keys import ALL_FITS, FitSpec
from calib.simulate import virtual_camera
from calib.targets import ChessboardTarget, View, load_image, views_from_detections
from calib.targets.pointsfile import zhang_views
from calib.trials import run_trials

DATA = Path(__file__).resolve().parent.parent.parent / "shared" / "data"
TARGET_RATIO = 2.0
#: Issue 11: the refinement with outlier rejection against cv2.calibrateCamera.
TARGET_RATIO_ROBUST = 3.0


def refiner(views: list[View], size: tuple[int, int], robust: bool = False) -> Run:
    """Steps (i)-(iii) done once; ``refine`` then times step (iv) alone."""
    return Run(Problem.build(views, size), frozenset(), OutlierPolicy(), robust, 200)


def refine(run: Run, key: str) -> CalibrationResult:
    """Step (iv) of one model (with the run's outlier rejection) and its result."""
    model_id, options = ALL_FITS.get(key, ("piecewise", {"segments": 2}))
    return run.result(run.fit(FitSpec(model_id, dict(options)), None), key, strict=False)


def zhang_published() -> dict[str, float]:
    """Zhang's result file: line 1 ``alpha gamma beta u0 v0``, then ``k1 k2``."""
    text = (DATA / "zhang" / "calibration-result-zhang-withdistortion.txt").read_text()
    lines = [line.split() for line in text.splitlines() if line.strip()]
    names = ("alpha", "gamma", "beta", "u0", "v0", "k1", "k2")
    return dict(zip(names, map(float, [*lines[0], *lines[1]]), strict=True))


def opencv_views(side: str = "left") -> list[View]:
    paths = sorted((DATA / "opencv-left").glob(f"{side}*.jpg"))
    board = ChessboardTarget((9, 6), 1.0)
    detections = [board.detect(load_image(p), p.name) for p in paths]
    missing = [d.name for d in detections if not d.ok]
    if missing:
        raise RuntimeError(f"chessboard not found in {missing}")
    return views_from_detections(detections, board)[0]


def timing_section(views: list[View]) -> str:
    import cv2
    import numpy as np

    size = (640, 480)
    plain = refiner(views, size)
    robust = refiner(views, size, robust=True)
    obj = [v.object_points.astype(np.float32) for v in views]
    img = [v.image_points.astype(np.float32) for v in views]

    def opencv() -> Any:
        return cv2.calibrateCamera(obj, img, size, None, None, flags=INIT_FLAGS)

    def opencv_one_thread() -> Any:
        threads = cv2.getNumThreads()
        cv2.setNumThreads(1)
        try:
            return opencv()
        finally:
            cv2.setNumThreads(threads)

    methods: dict[str, Callable[[], object]] = {
        "cv2.calibrateCamera (r2r4)": opencv,
        "cv2 one thread": opencv_one_thread,
    }
    for key in ALL_FITS:
        methods[f"refine {key}"] = partial(refine, plain, key)
    methods["refine piecewise, outlier rejection"] = partial(refine, robust, "piecewise")
    methods["calibrate(piecewise), init included"] = lambda: calibrate(views, size, "piecewise")
    times = interleaved_medians(methods, repeat=21)
    t_cv = times["cv2.calibrateCamera (r2r4)"]
    rows = [
        "| method | time (ms) | time / cv2.calibrateCamera | iterations (nfev) | RMS (px) |",
        "|---|---:|---:|---:|---:|",
        f"| cv2.calibrateCamera, r2r4 flags | {1e3 * t_cv:.1f} | 1.00 | - | {opencv()[0]:.5f} |",
        f"| cv2.calibrateCamera, one OpenCV thread (ours run on one) "
        f"| {1e3 * times['cv2 one thread']:.1f} | {times['cv2 one thread'] / t_cv:.2f} | - | - |",
    ]
    for key in ALL_FITS:
        fit = refine(plain, key)
        t = times[f"refine {key}"]
        rows.append(
            f"| ours: refine {key} (step iv) | {1e3 * t:.1f} | {t / t_cv:.2f} "
            f"| {fit.convergence.nfev} | {fit.rms:.5f} |"
        )
    fit = refine(robust, "piecewise")
    t_robust = times["refine piecewise, outlier rejection"]
    rows.append(
        f"| ours: refine piecewise with outlier rejection ({fit.n_outliers} rejected; "
        f"RMS all points {fit.rms_all:.5f}) | {1e3 * t_robust:.1f} | {t_robust / t_cv:.2f} "
        f"| {fit.convergence.nfev} | {fit.rms:.5f} |"
    )
    t_all = times["calibrate(piecewise), init included"]
    rows.append(
        f"| ours: calibrate(piecewise), steps i-iv | {1e3 * t_all:.1f} | {t_all / t_cv:.2f} | - | - |"
    )
    ratio = times["refine piecewise"] / t_cv
    ratio_1 = times["refine piecewise"] / times["cv2 one thread"]
    return (
        "### Refinement time on OpenCV's 13 left chessboards (702 corners, 86 parameters)\n\n"
        + "\n".join(rows)
        + f"\n\nTarget: piecewise refinement / cv2.calibrateCamera <= {TARGET_RATIO:.0f} — "
        f"measured **{ratio:.2f}** ({ratio_1:.2f} against OpenCV on one thread). "
        f"Target with outlier rejection (issue 11) <= {TARGET_RATIO_ROBUST:.0f} — measured "
        f"**{t_robust / t_cv:.2f}**. The "
        "refinement is Levenberg-Marquardt with each step solved through the Schur complement "
        "of the arrow-shaped J^T J (calib/schur.py: 6x6 pose blocks and the shared block, "
        "dense and small); an iteration is one residual evaluation and one Jacobian. With "
        "rejection the refits start at the last optimum with Gauss-Newton steps, one step "
        "per round while the outlier set changes, then to convergence.\n"
    )


def fit_table(result: ModelComparison) -> str:
    rows = [
        "| model | N | p | J (px²) | RMS (px) | GAIC | GMDL | alpha | gamma | beta | u0 | v0 "
        "| distortion | r2 | monotonic to corners |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---:|---|",
    ]
    for key, f in result.fits.items():
        k = f.intrinsics
        params = ", ".join(f"{n} {v:.6g}" for n, v in f.model.params.items())
        r2 = f"{f.r2:.6f}" if f.r2 is not None else "-"
        rows.append(
            f"| {key} | {f.N} | {f.p} | {f.J:.4f} | {f.rms:.5f} | {f.gaic:.4f} | {f.gmdl:.4f} "
            f"| {k.alpha:.4f} | {k.gamma:.5f} | {k.beta:.4f} | {k.u0:.4f} | {k.v0:.4f} "
            f"| {params} | {r2} | {'yes' if f.monotonic else 'no'} |"
        )
    sel = result.selection
    rows.append("")
    rows.append(
        f"eps² = J(r2r4) / (N - 2) = {sel['eps2']:.6g} px², L = {sel['L']:.0f} px. "
        f"GAIC prefers **{sel['gaic']}**, GMDL prefers **{sel['gmdl']}**; "
        f"`auto` (closed-form inverse only) chooses **{sel['auto']}**."
    )
    return "\n".join(rows)


def scaling_section() -> str:
    """Refinement time against the number of views (virtual chessboard camera)."""
    import numpy as np

    from calib.models import make_model
    from calib.simulate import chessboard_camera

    truth = make_model("r2r4", {"k1": -0.25, "k2": 0.08})
    rows = ["| views | points | time (ms) | ms per view |", "|---:|---:|---:|---:|"]
    for n_views in (10, 20, 40, 80):
        cam = chessboard_camera(truth, views=n_views)
        views = cam.views(0.1, np.random.default_rng(n_views))
        run = refiner(views, cam.image_size)
        t = interleaved_medians({"r": partial(refine, run, "piecewise")}, repeat=5)["r"]
        rows.append(
            f"| {n_views} | {len(run.data.image_points)} | {1e3 * t:.1f} "
            f"| {1e3 * t / n_views:.2f} |"
        )
    return (
        "### Piecewise refinement time against the number of views\n\n"
        "Virtual 640x480 camera, 9x6 board, 0.1 px noise; the arrow-shaped normal equations "
        "(a 6x6 block per view, solved through the Schur complement) keep the cost "
        "per view roughly constant.\n\n" + "\n".join(rows) + "\n"
    )


def zhang_section() -> str:
    pf = zhang_views(DATA / "zhang")
    result = calibrate(list(pf.views), pf.image_size, "all")
    assert isinstance(result, ModelComparison)
    r2r4 = result.fits["r2r4"]
    ours = {**r2r4.intrinsics.to_dict(), **r2r4.model.params}
    compare = ", ".join(f"{n} {ours[n]:.6g} ({v:g})" for n, v in zhang_published().items())
    return (
        "### Zhang's data (5 views x 256 points, 640x480)\n\n"
        + fit_table(result)
        + "\n\nr2r4 against Zhang's published result (in parentheses): "
        + compare
        + f"; J = {r2r4.J:.4f} (144.88), RMS = {r2r4.rms:.5f} px (0.3364).\n"
    )


def opencv_section(views: list[View]) -> str:
    result = calibrate(views, (640, 480), "all")
    assert isinstance(result, ModelComparison)
    return (
        "### OpenCV's left chessboards (13 views x 54 corners, 640x480, square = 1)\n\n"
        + fit_table(result)
        + "\n"
    )


def robust_section() -> str:
    """Issue 11: outlier rejection on real corners, beside cv2.calibrateCamera."""
    import cv2
    import numpy as np

    rows = [
        "| set | model | cv2.calibrateCamera RMS (all) | ours, no rejection: RMS (all) "
        "| ours, rejection: RMS inliers | RMS all | rejected | alpha (no rejection / rejection) "
        "| std(alpha) (no rej. / rej.) | verdict |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for side in ("left", "right"):
        views = opencv_views(side)
        obj = [v.object_points.astype(np.float32) for v in views]
        img = [v.image_points.astype(np.float32) for v in views]
        for key, flags in (("r2r4", INIT_FLAGS), ("opencv5", 0)):
            rms_cv = cv2.calibrateCamera(obj, img, (640, 480), None, None, flags=flags)[0]
            plain = calibrate(views, (640, 480), key, outlier_rejection=False)
            fit = calibrate(views, (640, 480), key)
            assert isinstance(plain, CalibrationResult) and isinstance(fit, CalibrationResult)
            share = fit.n_outliers / len(fit.residuals)
            rows.append(
                f"| OpenCV {side} (13 x 54) | {key} | {rms_cv:.4f} | {plain.rms:.4f} "
                f"| **{fit.rms:.4f}** | {fit.rms_all:.4f} | {fit.n_outliers} ({100 * share:.1f} %) "
                f"| {plain.intrinsics.alpha:.2f} / {fit.intrinsics.alpha:.2f} "
                f"| {plain.std['alpha']:.3f} / {fit.std['alpha']:.3f} "
                f"| {fit.verdict.status if fit.verdict else '-'} |"
            )
    return (
        "### Outlier rejection on real corners (issue 11)\n\n"
        "Same corners (calib.targets.base) for OpenCV and ours. cv2.calibrateCamera minimises over "
        "every corner: compare it with ours without rejection (ours adds the skew). With "
        "rejection (the default: fit, reject residuals > 5 robust sigmas, refit) the inlier RMS "
        "drops below the all-points RMS with a small rejected share.\n\n" + "\n".join(rows) + "\n"
    )


def simulation_section(trials: int = 8) -> str:
    parts = ["### The seed's virtual cameras (model.md section 7)\n"]
    for number in (1, 2):
        report = run_trials(virtual_camera(number), trials, seed=2026)
        parts.append(
            f"Camera {number}: truth {report.truth['model']} {report.truth['params']}, "
            f"{trials} trials, noise {report.noise} px. Mean ± std over trials; f(r) error = "
            "largest |f_fit - f_true| on [0, r2]; straight-lines test: line dev. = largest "
            "distance from the true lines, line bow = largest distance from the best straight "
            "line through each undistorted line (means over trials).\n\n" + report.table() + "\n"
        )
    return "\n".join(parts)


def run() -> str:
    views = opencv_views()
    return "\n".join(
        [
            "## Calibration (issue 3)\n",
            timing_section(views),
            scaling_section(),
            zhang_section(),
            opencv_section(views),
            robust_section(),
            simulation_section(),
        ]
    )
