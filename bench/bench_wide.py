"""Wide-angle lenses against cv2.fisheye: 1,000,000 points and the remap tables (issue 24).

Camera 1920x1080, fx = fy = 800 (the image corners about 80 degrees off axis).
OpenCV runs its fisheye (Kannala-Brandt) lens; ours runs `piecewise-theta` fitted
to it (tests.support.lenses.fitted_piecewise_theta: least squares on h(theta) up
to 85 degrees) and, for the tables, the same `kannala-brandt` lens too.

Points: pixels spread uniformly over the image; for each lens the exact
undistorted position is the lens's own angle solved to rounding (bisection on
the forward model), and the pixel is re-made from it by the forward model, so
every input has an exactly known answer. Errors are reported against it and
as round trips (undistort then distort back, each with its own library).
Every comparison is interleaved (bench.timing) and run twice: alone, and
beside a second process spinning on one CPU.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from bench.timing import MODES, contention, interleaved, load_average, ms
from calib import Intrinsics, distort_points, make_model, undistort_points
from calib.maps import build_maps
from calib.models import AngularModel
from calib.parallel import threads
from tests.support.lenses import fitted_piecewise_theta

K = Intrinsics(800.0, 0.0, 800.0, 959.5, 539.5)
SIZE = (1920, 1080)
D = {"k1": -0.02, "k2": 0.003, "k3": -0.0005, "k4": 0.00002}
#: The output camera of the tables: half the focal length (about 67 degrees at the sides).
P = np.array([[400.0, 0.0, 959.5], [0.0, 400.0, 539.5], [0.0, 0.0, 1.0]])
N_POINTS = 1_000_000
ROUNDS = 9
POINTS_TARGET, MAPS_TARGET, EXACT_PX = 0.2, 0.5, 1e-9


def _exact(model: AngularModel, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(pixels, their exact undistorted pixels under K) for uniform pixels of the image."""
    w, h = SIZE
    pix = np.stack([rng.uniform(0, w - 1, N_POINTS), rng.uniform(0, h - 1, N_POINTS)], axis=-1)
    xd = K.normalized_from_pixels(pix)
    rd = np.hypot(xd[:, 0], xd[:, 1])
    lo, hi = np.zeros_like(rd), np.full_like(rd, math.radians(89.0))
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        below = model.distorted_radius(mid) < rd
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    theta = 0.5 * (lo + hi)
    direction = xd / np.maximum(rd, 1e-300)[:, None]
    xy = np.tan(theta)[:, None] * direction
    return K.pixels_from_normalized(model.distort(xy)), K.pixels_from_normalized(xy)


def run() -> str:
    kb = make_model("kannala-brandt", D)
    assert isinstance(kb, AngularModel)
    pt, deviation = fitted_piecewise_theta(kb, math.radians(85.0))
    assert isinstance(pt, AngularModel)
    Dv = np.array(list(D.values()))
    rng = np.random.default_rng(2026)
    pix_kb, exact_kb = _exact(kb, rng)
    pix_pt, exact_pt = _exact(pt, rng)
    src_kb = pix_kb.reshape(-1, 1, 2)

    def cv_points() -> np.ndarray:
        return cv2.fisheye.undistortPoints(src_kb, K.K, Dv, P=K.K).reshape(-1, 2)

    def our_points() -> np.ndarray:
        return undistort_points(pix_pt, K, pt, P=K.K)

    cv_out, our_out = cv_points(), our_points()
    err_cv = float(np.abs(cv_out - exact_kb).max())
    err_ours = float(np.abs(our_out - exact_pt).max())
    cv_back = cv2.fisheye.distortPoints(
        K.normalized_from_pixels(cv_out).reshape(-1, 1, 2), K.K, Dv
    ).reshape(-1, 2)
    trip_cv = float(np.abs(cv_back - pix_kb).max())
    trip_ours = float(np.abs(distort_points(our_out, K, pt, P=K.K) - pix_pt).max())

    def cv_maps() -> object:
        return cv2.fisheye.initUndistortRectifyMap(K.K, Dv, np.eye(3), P, SIZE, cv2.CV_32FC1)

    maps = {
        "cv": cv_maps,
        "pt": lambda: build_maps(K, pt, SIZE, new_camera=P),
        "pt_nomask": lambda: build_maps(K, pt, SIZE, new_camera=P, valid=False),
        "kb": lambda: build_maps(K, kb, SIZE, new_camera=P),
        "pt_distort": lambda: build_maps(K, pt, SIZE, new_camera=P, direction="distort"),
    }
    ref_x, ref_y = cv_maps()
    ours_kb = build_maps(K, kb, SIZE, new_camera=P)
    v = ours_kb.valid
    assert ours_kb.map2 is not None
    kb_table_err = float(
        max(np.abs(ours_kb.map1[v] - ref_x[v]).max(), np.abs(ours_kb.map2[v] - ref_y[v]).max())
    )
    n_threads = threads()
    lines = [
        "## Wide-angle lenses: points and tables against cv2.fisheye (issue 24)",
        "",
        f"1920x1080, fx = 800 (corners about 80 degrees off axis). OpenCV: its fisheye lens "
        f"D = ({', '.join(f'{x:g}' for x in D.values())}). Ours: `piecewise-theta` (3 segments) "
        f"fitted to it up to 85 degrees (largest deviation {deviation * K.alpha:.3f} px), "
        "undistorted in one compiled pass (seeded cubic root in theta, tan(theta)/r_d, "
        "calib.models.radial_inverse.seeded_kernel with angular=True); for the tables also "
        "`kannala-brandt` itself (calib.maps.kernels.undistort_angular_kernel). "
        f"OpenCV runs with its default threading ({cv2.getNumThreads()} threads); ours with "
        f"{n_threads} threads.",
        "",
        f"Errors on 1,000,000 points (exact answers, see bench/bench_wide.py): "
        f"cv2.fisheye.undistortPoints (default criteria) **{err_cv:.2e} px** from the exact "
        f"position, round trip through cv2.fisheye.distortPoints **{trip_cv:.2e} px**; ours "
        f"**{err_ours:.2e} px** and **{trip_ours:.2e} px**. Our kannala-brandt tables against "
        f"cv2.fisheye.initUndistortRectifyMap: largest difference {kb_table_err:.1e} px "
        f"(valid entries, {v.mean():.1%} of the table).",
        "",
    ]
    verdicts = []
    for mode in MODES:
        with contention(mode != MODES[0]):
            load = load_average()
            tp = interleaved({"cv": cv_points, "ours": our_points}, rounds=ROUNDS, warmup=1)
            tm = interleaved(maps, rounds=ROUNDS, warmup=1)
        lines += [
            f"### {mode} (load average before: {load})",
            "",
            "| method | median (best) | median / OpenCV (best) | CPU / OpenCV |",
            "|---|---:|---:|---:|",
        ]
        rows = [
            (tp, "cv", "cv", "(a) cv2.fisheye.undistortPoints, 1M points, default criteria"),
            (tp, "ours", "cv", "ours: undistort_points, piecewise-theta, 1M points"),
            (tm, "cv", "cv", "(b) cv2.fisheye.initUndistortRectifyMap, float32"),
            (tm, "pt", "cv", "ours: build_maps, piecewise-theta, float32 + mask"),
            (tm, "pt_nomask", "cv", "ours: build_maps, piecewise-theta, valid=False"),
            (tm, "kb", "cv", "ours: build_maps, kannala-brandt, float32 + mask"),
            (tm, "pt_distort", "cv", "ours: distort tables, piecewise-theta (seeded closed form)"),
        ]
        for t, key, base, label in rows:
            b = t[base]
            lines.append(
                f"| {label} | {ms(t[key].median)} ({ms(t[key].best)}) | "
                f"**{t[key].median / b.median:.2f}** ({t[key].best / b.best:.2f}) | "
                f"{t[key].cpu_median / b.cpu_median:.2f} |"
            )
        lines.append("")
        points_ratio = tp["ours"].median / tp["cv"].median
        maps_ratio = max(tm["pt"].median, tm["kb"].median) / tm["cv"].median
        ok_points = points_ratio <= POINTS_TARGET and trip_ours <= EXACT_PX
        verdicts.append(
            f"- {mode}: points ours / (a) {points_ratio:.2f} "
            f"({'met' if ok_points else 'NOT met'}); tables ours / (b) {maps_ratio:.2f} "
            f"({'met' if maps_ratio <= MAPS_TARGET else 'NOT met'})"
        )
    lines += [
        f"Targets: points ours / (a) <= {POINTS_TARGET} (median) with a round trip within "
        f"{EXACT_PX:g} px; tables (the slower of our two lenses, with the mask) / (b) <= "
        f"{MAPS_TARGET}.",
        "",
        *verdicts,
    ]
    return "\n".join(lines)
