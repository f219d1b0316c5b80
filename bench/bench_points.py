"""Undistorting 1,000,000 pixel points: the closed form vs cv2.undistortPoints (issue 2).

Camera 1920x1080, fx = fy = 1000. OpenCV runs the `r2r4` lens k = (-0.3, 0.1);
ours runs the `piecewise` lens of the same strength (least-squares fit of its
f(r) to that lens's over the image). Ground truth for each lens: pixels spread
uniformly over the image are undistorted by the generic Newton solver to 1e-14
and then re-distorted by the forward model, so every input pixel has an exactly
known undistorted position (the forward model is the primitive).
"""

from __future__ import annotations

import cv2
import numba
import numpy as np

from bench.timing import interleaved_medians
from calib import Intrinsics, make_model, undistort_points
from calib.models.base import RadialModel
from calib.solvers import invert_distortion

N_POINTS = 1_000_000
K = Intrinsics(1000.0, 0.0, 1000.0, 959.5, 539.5)
SIZE = (1920, 1080)
K1, K2 = -0.3, 0.1
TARGET_PX = 1e-9


def similar_piecewise(reference: RadialModel, r_max: float) -> RadialModel:
    """Least-squares (f1, d1, f2) whose f(r) matches ``reference`` on [0, r_max], r2 = r_max."""
    template = make_model("piecewise", None, r2=r_max)
    assert isinstance(template, RadialModel)
    r = np.linspace(0, r_max, 400)
    f_ref = reference.radial_function(r)
    base = template.radial_function(r)  # f at the initial (1, 0, 1)
    J = template.radial_param_jacobian(r)
    delta, *_ = np.linalg.lstsq(J, f_ref - base, rcond=None)
    model = template.with_params(template.vector + delta)
    assert isinstance(model, RadialModel)
    return model


def exact_points(model: RadialModel, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(pixels, their exact undistorted pixels under camera matrix K)."""
    w, h = SIZE
    pix = np.stack([rng.uniform(0, w - 1, N_POINTS), rng.uniform(0, h - 1, N_POINTS)], axis=-1)
    xy, ok = invert_distortion(model, K.normalized_from_pixels(pix))
    assert ok.all()
    return K.pixels_from_normalized(model.distort(xy)), K.pixels_from_normalized(xy)


def run() -> str:
    rng = np.random.default_rng(2026)
    r2r4 = make_model("r2r4", {"k1": K1, "k2": K2})
    assert isinstance(r2r4, RadialModel)
    corner = K.normalized_from_pixels(np.array([[0.0, 0.0]]))
    r_corner = float(np.hypot(*invert_distortion(r2r4, corner)[0][0]))
    piecewise = similar_piecewise(r2r4, r_corner)

    pix_cv, exact_cv = exact_points(r2r4, rng)
    pix_pw, exact_pw = exact_points(piecewise, rng)
    dist = np.array([K1, K2, 0.0, 0.0, 0.0])
    src_cv = pix_cv.reshape(-1, 1, 2)

    def opencv(iterations: int | None) -> np.ndarray:
        if iterations is None:
            out = cv2.undistortPoints(src_cv, K.K, dist, P=K.K)
        else:
            crit = (cv2.TERM_CRITERIA_COUNT, iterations, 0.0)
            out = cv2.undistortPoints(src_cv, K.K, dist, None, None, K.K, crit)
        return out.reshape(-1, 2)

    def ours() -> np.ndarray:
        return undistort_points(pix_pw, K, piecewise, P=K.K)

    err_default = float(np.abs(opencv(None) - exact_cv).max())
    matched = None
    for n in range(5, 400):
        if float(np.abs(opencv(n) - exact_cv).max()) <= TARGET_PX:
            matched = n
            break
    assert matched is not None, "cv2.undistortPoints never reached 1e-9 px"
    err_matched = float(np.abs(opencv(matched) - exact_cv).max())
    err_ours = float(np.abs(ours() - exact_pw).max())

    threads = numba.get_num_threads()

    def ours_one_thread() -> np.ndarray:
        numba.set_num_threads(1)
        try:
            return ours()
        finally:
            numba.set_num_threads(threads)

    t = interleaved_medians(
        {
            "ours": ours,
            "ours_1": ours_one_thread,
            "default": lambda: opencv(None),
            "matched": lambda: opencv(matched),
        }
    )
    ratio_a = t["ours"] / t["default"]
    speedup_b = t["matched"] / t["ours"]
    p = piecewise.params
    lines = [
        "## Undistorting 1,000,000 points (issue 2)",
        "",
        f"1920x1080, fx = 1000. OpenCV: `r2r4` k = ({K1}, {K2}). Ours: `piecewise` of the same strength "
        f"(f1 = {p['f1']:.5f}, d1 = {p['d1']:.5f}, f2 = {p['f2']:.5f}, r2 = {piecewise.options['r2']:.4f}), closed form.",
        "Errors against exactly known undistorted positions (see bench/bench_points.py). "
        f"OpenCV runs with its default threading ({cv2.getNumThreads()} threads).",
        "",
        "| method | time (ms) | time / OpenCV default | max error (px) |",
        "|---|---:|---:|---:|",
        f"| ours: piecewise closed form ({threads} numba threads) | {t['ours'] * 1e3:.1f} | {ratio_a:.2f} | {err_ours:.2e} |",
        f"| ours, 1 thread (for reference) | {t['ours_1'] * 1e3:.1f} | {t['ours_1'] / t['default']:.2f} | {err_ours:.2e} |",
        f"| (a) cv2.undistortPoints, default (5 iterations) | {t['default'] * 1e3:.1f} | 1.00 | {err_default:.2e} |",
        f"| (b) cv2.undistortPoints, {matched} iterations (smallest reaching 1e-9 px) | {t['matched'] * 1e3:.1f} "
        f"| {t['matched'] / t['default']:.2f} | {err_matched:.2e} |",
        "",
        f"Targets: ours / (a) <= 1.0 — measured **{ratio_a:.2f}**; (b) / ours >= 5 — measured **{speedup_b:.1f}x**; "
        f"ours exact to 1e-9 px — measured **{err_ours:.1e} px**.",
    ]
    return "\n".join(lines)
