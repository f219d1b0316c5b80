"""Projection uncertainty and projection diff (issue 15): the cost of a 1080p grid.

A simulated 1920x1080 camera (``calib.simulate.chessboard_camera``, f = 1400 px,
10 views of a 9x6 board, 0.2 px noise) is calibrated once per model; then
``uncertainty_grid`` over grids of the 1080p image (64x36, 240x135, every pixel)
is timed against ``cv2.undistortPoints`` of the same pixels with the same lens
(r2r4 is OpenCV's (k1, k2, 0, 0, 0)) and against our own ``undistort_points``:
the uncertainty has to unproject every pixel too, so those are the in-process
baselines. ``projection_diff`` of two calibrations is timed the same way.
Methods take turns in one run (bench.timing), so load hits them alike.
"""

from __future__ import annotations

import numpy as np

from bench.timing import interleaved, load_average, ms
from calib.calibration import CalibrationResult, calibrate
from calib.camera import pixel_grid
from calib.checks.diff import projection_diff
from calib.checks.uncertainty import uncertainty_grid
from calib.models import make_model
from calib.points import undistort_points
from calib.profiles import Profile
from calib.simulate import chessboard_camera

SIZE = (1920, 1080)
GRIDS = ((64, 36), (240, 135), SIZE)
#: (rounds, warm-up calls) per grid: every pixel of 1080p takes tens of seconds a call.
ROUNDS = {GRIDS[0]: (9, 1), GRIDS[1]: (5, 1), GRIDS[2]: (1, 0)}


def _fit(model: str, seed: int) -> Profile:
    cam = chessboard_camera(
        make_model("r2r4", {"k1": -0.25, "k2": 0.08}), image_size=SIZE, focal=1400.0, views=10
    )
    result = calibrate(cam.views(0.2, np.random.default_rng(seed)), SIZE, model)
    assert isinstance(result, CalibrationResult)
    return result.to_profile()


def _opencv(profile: Profile, pixels: np.ndarray) -> object:
    import cv2

    dist = np.array([profile.model.params["k1"], profile.model.params["k2"], 0.0, 0.0, 0.0])
    return cv2.undistortPoints(pixels.reshape(-1, 1, 2), profile.intrinsics.K, dist)


def run() -> str:
    profiles = {m: _fit(m, 1) for m in ("r2r4", "piecewise")}
    second = _fit("r2r4", 2)
    r2r4 = profiles["r2r4"]
    lines = [
        "## Projection uncertainty and diff (1920x1080)",
        "",
        "Median wall time per call (interleaved rounds; one round for every pixel); ratios against `cv2.undistortPoints` "
        "of the same pixels with the same r2r4 lens, and against our `undistort_points` "
        f"(load average {load_average()}).",
        "",
        "| grid | pixels | method | median | / cv2.undistortPoints | / our undistort_points |",
        "|---|---|---|---|---|---|",
    ]
    for grid in GRIDS:
        pixels = pixel_grid(SIZE, *grid).reshape(-1, 2).astype(np.float32)
        methods = {
            "cv2.undistortPoints": lambda p=pixels: _opencv(r2r4, p),
            "undistort_points": lambda p=pixels: undistort_points(p, r2r4.intrinsics, r2r4.model),
            **{
                f"uncertainty_grid ({m})": (lambda g=grid, p=prof: uncertainty_grid(p, g))
                for m, prof in profiles.items()
            },
            "projection_diff (r2r4)": lambda g=grid: projection_diff(r2r4, second, grid=g),
        }
        rounds, warmup = ROUNDS[grid]
        timings = interleaved(methods, rounds=rounds, warmup=warmup)
        cv, ours = timings["cv2.undistortPoints"].median, timings["undistort_points"].median
        for name, t in timings.items():
            lines.append(
                f"| {grid[0]}x{grid[1]} | {grid[0] * grid[1]:,} | {name} | {ms(t.median)} | "
                f"{t.median / cv:.1f} | {t.median / ours:.1f} |"
            )
    lines += [
        "",
        "The uncertainty of a pixel costs its unprojection plus a few small matrix products "
        "(the 2xM pixel Jacobian at the fixed ray, the rotation term, G Σ Gᵀ, a 2x2 "
        "eigenvalue); the rotation fit is done once per call over <= 576 rays.",
    ]
    return "\n".join(lines)
