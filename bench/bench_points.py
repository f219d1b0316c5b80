"""Undistorting 1,000,000 pixel points: the closed form vs cv2.undistortPoints (issues 2 and 16).

Camera 1920x1080, fx = fy = 1000. OpenCV runs the `r2r4` lens k = (-0.3, 0.1);
ours runs the `piecewise` lens of the same strength (least-squares fit of its
f(r) to that lens's over the image). Ground truth for each lens: pixels spread
uniformly over the image are undistorted by the generic Newton solver to 1e-14
and then re-distorted by the forward model, so every input pixel has an exactly
known undistorted position (the forward model is the primitive). Every
comparison is interleaved (bench.timing) and run twice: alone, and beside a
second process spinning on one CPU.
"""

from __future__ import annotations

import cv2
import numba
import numpy as np

from bench.timing import MODES, contention, interleaved, load_average, ms
from calib import undistort_points
from calib.models.base import RadialModel
from calib.models.iterative import invert_distortion
from calib.parallel import threads
from tests.support.lenses import HD, HD_SIZE, SAMPLES, reference_lenses

N_POINTS = 1_000_000
K, SIZE = HD, HD_SIZE
K1, K2 = (SAMPLES["r2r4"][0][name] for name in ("k1", "k2"))
TARGET_PX = 1e-9
RATIO_TARGET = 0.5
ROUNDS = 11


def exact_points(model: RadialModel, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(pixels, their exact undistorted pixels under camera matrix K)."""
    w, h = SIZE
    pix = np.stack([rng.uniform(0, w - 1, N_POINTS), rng.uniform(0, h - 1, N_POINTS)], axis=-1)
    xy, ok = invert_distortion(model, K.normalized_from_pixels(pix))
    assert ok.all()
    return K.pixels_from_normalized(model.distort(xy)), K.pixels_from_normalized(xy)


def run() -> str:
    rng = np.random.default_rng(2026)
    r2r4, lenses = reference_lenses()
    piecewise = lenses["piecewise"]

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

    n_threads = threads()

    def ours_one_thread() -> np.ndarray:
        numba.set_num_threads(1)
        try:
            return ours()
        finally:
            numba.set_num_threads(n_threads)

    p = piecewise.params
    lines = [
        "## Undistorting 1,000,000 points (issues 2 and 16)",
        "",
        f"1920x1080, fx = 1000. OpenCV: `r2r4` k = ({K1}, {K2}). Ours: `piecewise` of the same "
        f"strength (f1 = {p['f1']:.5f}, d1 = {p['d1']:.5f}, f2 = {p['f2']:.5f}, "
        f"r2 = {piecewise.options['r2']:.4f}), closed-form inverse (for arrays this large its "
        "vectorised path: a polynomial seed per segment planned from the closed form, then "
        "Newton steps; calib.models.radial_inverse.seeded_kernel).",
        "Errors against exactly known undistorted positions (see bench/bench_points.py). "
        f"OpenCV runs with its default threading ({cv2.getNumThreads()} threads); ours with "
        f"{n_threads} threads sharing chunks of points (calib.parallel).",
        "",
    ]
    verdicts = []
    slow = None
    for mode in MODES:
        with contention(mode != MODES[0]):
            load = load_average()
            methods = {"ours": ours, "ours_1": ours_one_thread, "default": lambda: opencv(None)}
            if slow is None:
                methods["matched"] = lambda: opencv(matched)
            t = interleaved(methods, rounds=ROUNDS, warmup=1)
        slow = t.get("matched", slow)
        base = t["default"]
        ratio = t["ours"].median / base.median
        lines += [
            f"### {mode} (load average before: {load})",
            "",
            "| method | median (best) | median / OpenCV default (best) | CPU / OpenCV | "
            "max error (px) |",
            "|---|---:|---:|---:|---:|",
        ]
        for key, label, err in (
            ("ours", f"ours: piecewise, seeded closed form ({n_threads} threads)", err_ours),
            ("ours_1", "ours, 1 thread", err_ours),
            ("default", "(a) cv2.undistortPoints, default (5 iterations)", err_default),
        ):
            lines.append(
                f"| {label} | {ms(t[key].median)} ({ms(t[key].best)}) | "
                f"**{t[key].median / base.median:.2f}** ({t[key].best / base.best:.2f}) | "
                f"{t[key].cpu_median / base.cpu_median:.2f} | {err:.2e} |"
            )
        if "matched" in t:
            lines.append(
                f"| (b) cv2.undistortPoints, {matched} iterations (smallest reaching 1e-9 px) | "
                f"{ms(t['matched'].median)} | {t['matched'].median / base.median:.2f} | "
                f"{t['matched'].cpu_median / base.cpu_median:.2f} | {err_matched:.2e} |"
            )
        lines.append("")
        met = ratio <= RATIO_TARGET and err_ours <= TARGET_PX
        verdicts.append(f"- {mode}: ours / (a) {ratio:.2f} ({'met' if met else 'NOT met'})")
    assert slow is not None
    lines += [
        f"Targets: ours / (a) <= {RATIO_TARGET} (median) and ours exact to 1e-9 px — "
        f"measured **{err_ours:.1e} px**; (b) / ours = "
        f"{slow.median / t['ours'].median:.1f}x in the last mode.",
        "",
        *verdicts,
    ]
    return "\n".join(lines)
