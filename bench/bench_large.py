"""Calibration from 5 Mpx images end to end, against OpenCV's classic pipeline (issue 26).

OpenCV's 13 left boards (9x6) upscaled 4x to 2560x1920 (``cv2.INTER_CUBIC``) and
written as PNG files. End to end, from the files: ours is
:func:`calib.calibration.calibrate_images` with the default model and the quality
gate, images decoded when detected (every core, then one thread for the speed-up of
the second core); OpenCV's classic pipeline is ``cv2.imread``, ``findChessboardCorners``
(ADAPTIVE_THRESH | NORMALIZE_IMAGE), ``cornerSubPix`` (11x11, 30 iterations, 0.001 px)
and ``calibrateCamera``. Rounds interleaved (bench.timing). Target: ours at most 3x
the classic pipeline's wall time. The calibration's inlier RMS and rejected share
are compared with those of the previous detection (``findChessboardCornersSB`` with
EXHAUSTIVE | ACCURACY on the full-size image, the classic detector as fallback), run
once in the same benchmark.

Corner accuracy on rendered boards (calib.simulate: exact corners known) at 2 and
5 Mpx, blur 1.5 px, noise 3 grey levels, an r1r2 lens with ~9 % distortion at the
corners: ours, SB with and without ACCURACY, classic + cornerSubPix, all at full size;
RMS error of border and interior corners apart. ChArUco's detector, which searches
the full-size image, is timed on one rendered 5 Mpx board.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path

import cv2
import numpy as np

from bench.timing import interleaved, load_average
from calib.calibration import CalibrationResult, calibrate, calibrate_images
from calib.models import make_model
from calib.simulate import render_targets, target_camera
from calib.targets import ChessboardTarget, Detection, load_image, make_target
from calib.targets.chessboard import CLASSIC_FLAGS, SB_FLAGS
from calib.targets.views import views_from_detections

DATA = Path(__file__).resolve().parent.parent.parent / "shared" / "data" / "opencv-left"
SIZE = (2560, 1920)
PATTERN = (9, 6)
TARGET_RATIO = 3.0
ROUNDS = 3
CLASSIC_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3)


def upscaled_files(folder: Path) -> list[Path]:
    paths = []
    for p in sorted(DATA.glob("left*.jpg")):
        big = cv2.resize(cv2.imread(str(p), cv2.IMREAD_GRAYSCALE), SIZE, cv2.INTER_CUBIC)
        out = folder / (p.stem + ".png")
        cv2.imwrite(str(out), big)
        paths.append(out)
    return paths


def classic_corners(gray: np.ndarray) -> np.ndarray | None:
    found, corners = cv2.findChessboardCorners(gray, PATTERN, flags=CLASSIC_FLAGS)
    if not found:
        return None
    return cv2.cornerSubPix(gray, corners, (11, 11), (-1, -1), CLASSIC_CRITERIA)


def opencv_pipeline(paths: list[Path]) -> tuple[float, int]:
    """The classic pipeline's all-corner RMS and the number of boards it found."""
    obj = np.zeros((PATTERN[0] * PATTERN[1], 3), np.float32)
    obj[:, :2] = np.mgrid[0 : PATTERN[0], 0 : PATTERN[1]].T.reshape(-1, 2)
    img = [c for p in paths if (c := classic_corners(cv2.imread(str(p), 0))) is not None]
    return float(cv2.calibrateCamera([obj] * len(img), img, SIZE, None, None)[0]), len(img)


def ours(paths: list[Path], workers: int | None = None) -> CalibrationResult:
    """``calibrate_images`` from the files (detection on ``workers`` threads; None: every core)."""
    images = [(p.name, partial(load_image, p)) for p in paths]
    result = calibrate_images(images, ChessboardTarget(PATTERN, 1.0), workers=workers)[1]
    assert isinstance(result, CalibrationResult)
    return result


def previous_detect(board: ChessboardTarget, gray: np.ndarray, name: str) -> Detection:
    """The detection before issue 26: full-size SB with ACCURACY, classic as fallback."""
    found, corners = cv2.findChessboardCornersSB(gray, PATTERN, flags=SB_FLAGS)
    if not found:
        corners = classic_corners(gray)
    size = (gray.shape[1], gray.shape[0])
    if corners is None:
        return Detection(name, size, None, "not found")
    return Detection(name, size, np.asarray(corners, np.float64).reshape(-1, 2))


def quality(result: CalibrationResult) -> str:
    share = 100.0 * result.n_outliers / len(result.residuals)
    return f"{result.rms:.3f} px | {share:.1f} %"


def end_to_end(paths: list[Path]) -> list[str]:
    methods: dict[str, Callable[[], object]] = {
        "opencv": partial(opencv_pipeline, paths),
        "ours": partial(ours, paths),
        "ours1": partial(ours, paths, 1),
    }
    t = interleaved(methods, ROUNDS, warmup=1)
    board = ChessboardTarget(PATTERN, 1.0)
    t0 = time.perf_counter()
    before = [previous_detect(board, load_image(p), p.name) for p in paths]
    t_before = time.perf_counter() - t0
    old = calibrate(views_from_detections(before, board)[0], SIZE)
    assert isinstance(old, CalibrationResult)
    fit = ours(paths)
    rms_cv, found_cv = opencv_pipeline(paths)
    t_cv, t_ours, t_one = (t[k].median for k in ("opencv", "ours", "ours1"))
    ratio = t_ours / t_cv
    verdict = "met" if ratio <= TARGET_RATIO else "NOT met"
    return [
        "| pipeline | wall time (median) | / OpenCV classic | boards | inlier RMS | rejected |",
        "|---|---:|---:|---:|---:|---:|",
        f"| OpenCV classic (findChessboardCorners + cornerSubPix + calibrateCamera) "
        f"| {t_cv:.2f} s | 1.00 | {found_cv} | all corners {rms_cv:.3f} px | - |",
        f"| ours, every core | {t_ours:.2f} s | **{ratio:.2f}** | {len(fit.per_view_rms)} | {quality(fit)} |",
        f"| ours, one detection thread | {t_one:.2f} s | {t_one / t_cv:.2f} | {len(fit.per_view_rms)} "
        f"| {quality(fit)} |",
        f"| previous: full-size SB EXHAUSTIVE + ACCURACY, one thread (detection alone, once) "
        f"| {t_before:.1f} s | {t_before / t_cv:.1f} | {len(old.per_view_rms)} | {quality(old)} |",
        "",
        f"Target: ours at most {TARGET_RATIO:.0f}x the classic pipeline: {ratio:.2f}, {verdict}. "
        f"Speed-up of the second core: {t_one / t_ours:.2f}x (the same call with detection "
        "on one thread; it is the second core's only where one is free: see the load "
        "average below). The previous full-size detection took "
        f"{t_before / len(paths):.1f} s per image; ChArUco's detector (not reduced) takes "
        f"{charuco_seconds():.2f} s on a rendered 2592x1944 board.",
    ]


def charuco_seconds() -> float:
    """Median time of ``CharucoTarget.detect`` on one rendered 5 Mpx board (12x9 squares)."""
    board = make_target("charuco", "12x9", 20.0, 15.0, "DICT_5X5_100")
    lens = make_model("r1r2", {"k1": -0.08, "k2": -0.04})
    camera = target_camera(lens, board, (2592, 1944), 2000.0, views=4, fill=0.55)
    (image,) = render_targets(camera, board, views=[0], blur_sigma=1.5)
    return interleaved({"charuco": partial(board.detect, image)}, 5, warmup=1)["charuco"].median


def rendered_boards(size: tuple[int, int]) -> tuple[list[np.ndarray], list[np.ndarray]]:
    board = ChessboardTarget(PATTERN, 20.0)
    lens = make_model("r1r2", {"k1": -0.08, "k2": -0.04})
    camera = target_camera(lens, board, size, 0.78 * size[0], views=4, fill=0.55)
    images = render_targets(
        camera, board, views=[0, 2], blur_sigma=1.5, noise_sigma=3.0, rng=np.random.default_rng(0)
    )
    truth = camera.project()
    return images, [truth[0], truth[2]]


def _sb(flags: int) -> Callable[[np.ndarray], np.ndarray | None]:
    def run(gray: np.ndarray) -> np.ndarray | None:
        found, corners = cv2.findChessboardCornersSB(gray, PATTERN, flags=flags)
        return corners if found else None

    return run


def corner_errors() -> list[str]:
    board = ChessboardTarget(PATTERN, 20.0)
    detectors: dict[str, Callable[[np.ndarray], np.ndarray | None]] = {
        "ours (coarse to fine)": lambda g: board.detect(g).corners,
        "SB EXHAUSTIVE + ACCURACY": _sb(SB_FLAGS),
        "SB EXHAUSTIVE": _sb(cv2.CALIB_CB_EXHAUSTIVE),
        "classic + cornerSubPix 11x11": classic_corners,
    }
    cols, rows = PATTERN
    j, i = np.mgrid[0:rows, 0:cols]
    border = ((i == 0) | (i == cols - 1) | (j == 0) | (j == rows - 1)).ravel()
    rows_out = [
        "| image | detector | border RMS (px) | interior RMS (px) | max (px) | time per image |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for size in ((1600, 1200), (2592, 1944)):
        images, truths = rendered_boards(size)
        for label, detect in detectors.items():
            errors, t = [], 0.0
            for gray, exact in zip(images, truths, strict=True):
                t0 = time.perf_counter()
                found = detect(gray)
                t += time.perf_counter() - t0
                if found is None:
                    errors = []
                    break
                pts = np.asarray(found, np.float64).reshape(-1, 2)
                e = [np.linalg.norm(f - exact, axis=1) for f in (pts, pts[::-1])]
                errors.append(min(e, key=lambda x: float(x.mean())))
            if not errors:
                rows_out.append(f"| {size[0]}x{size[1]} | {label} | not found | | | |")
                continue
            err = np.concatenate(errors)
            mask = np.tile(border, len(errors))
            rms_b = float(np.sqrt(np.mean(err[mask] ** 2)))
            rms_i = float(np.sqrt(np.mean(err[~mask] ** 2)))
            rows_out.append(
                f"| {size[0]}x{size[1]} | {label} | {rms_b:.4f} | {rms_i:.4f} | {err.max():.4f} "
                f"| {t / len(images):.2f} s |"
            )
    return rows_out


def run() -> str:
    with tempfile.TemporaryDirectory() as tmp:
        paths = upscaled_files(Path(tmp))
        table = end_to_end(paths)
    errors = corner_errors()
    return "\n".join(
        [
            "## Calibration from 5 Mpx images (bench/bench_large.py, issue 26)",
            "",
            "OpenCV's 13 left boards upscaled 4x to 2560x1920 (INTER_CUBIC, PNG files), end "
            "to end from the files (read, detect, fit, quality gate), against OpenCV's classic "
            f"pipeline on the same files in the same run ({ROUNDS} interleaved rounds). Images "
            "of 1536 px and more are searched on a copy reduced to 1024 px and each corner is "
            "refined at full size in a window of a third of its local square "
            "(calib/targets/coarse.py).",
            "",
            *table,
            "",
            "### Corner error on rendered boards (exact corners known)",
            "",
            "Two views per size, r1r2 lens (~9 % distortion at the corners), blur 1.5 px, "
            "noise 3 grey levels; every detector at full size.",
            "",
            *errors,
            "",
            f"Load average before the last run: {load_average()}.",
        ]
    )


if __name__ == "__main__":
    print(run())
