"""Building cv2.remap tables on a 1920x1080 camera (issue 4).

Camera fx = fy = 1000, principal point at the centre, new camera matrix = A.
OpenCV builds its tables for the `r2r4` lens k = (-0.3, 0.1); ours are built
for the `piecewise` lens of the same strength (least-squares fit of f(r), as
in bench_points) and, for reference, for the same `r2r4` lens, whose tables
are compared with OpenCV's entry by entry. The distort tables (raw pixel ->
ideal pixel) of the piecewise lens are built with its closed-form inverse and
with the same lens through the generic iterative solver, which is what a
model without a closed form costs.
"""

from __future__ import annotations

import itertools
import statistics

import cv2
import numba
import numpy as np

from bench.bench_points import similar_piecewise
from bench.timing import interleaved_medians
from calib import Intrinsics, make_model
from calib.maps import build_maps
from calib.models.base import RadialModel
from calib.models.piecewise import Piecewise
from calib.solvers import invert_distortion

K = Intrinsics(1000.0, 0.0, 1000.0, 959.5, 539.5)
SIZE = (1920, 1080)
K1, K2 = -0.3, 0.1
ROUNDS = 25


class IterativePiecewise(Piecewise):
    """The piecewise lens with its closed-form inverse switched off (generic solver)."""

    closed_form_inverse = False


def run() -> str:
    r2r4 = make_model("r2r4", {"k1": K1, "k2": K2})
    assert isinstance(r2r4, RadialModel)
    corner = K.normalized_from_pixels(np.array([[0.0, 0.0]]))
    r_corner = float(np.hypot(*invert_distortion(r2r4, corner)[0][0]))
    piecewise = similar_piecewise(r2r4, r_corner)
    iterative = IterativePiecewise(piecewise.params, **piecewise.options)
    dist = r2r4.opencv_coefficients()
    P = K.K

    def opencv(m1type: int) -> tuple[np.ndarray, np.ndarray]:
        return cv2.initUndistortRectifyMap(K.K, dist, None, P, SIZE, m1type)

    fresh = itertools.count(1)

    def new_camera_first_tables() -> object:
        """A camera not seen before (its valid region is traced, not cached)."""
        K_new = Intrinsics(K.alpha, K.gamma, K.beta, K.u0 + 1e-9 * next(fresh), K.v0)
        return build_maps(K_new, piecewise, SIZE, new_camera=P)

    methods = {
        "cv_float": lambda: opencv(cv2.CV_32FC1),
        "ours_float": lambda: build_maps(K, piecewise, SIZE, new_camera=P),
        "ours_cold": new_camera_first_tables,
        "ours_r2r4": lambda: build_maps(K, r2r4, SIZE, new_camera=P),
        "cv_fixed": lambda: opencv(cv2.CV_16SC2),
        "ours_fixed": lambda: build_maps(K, piecewise, SIZE, new_camera=P, map_type="fixed16"),
    }
    # One call of each per round, interleaved; the median and the best round
    # of each ratio are reported (the best is the least disturbed by the
    # other jobs on this shared machine).
    interleaved_medians(methods, repeat=1, warmup=2)
    rounds = [interleaved_medians(methods, repeat=1, warmup=0) for _ in range(ROUNDS)]
    median = {k: statistics.median(r[k] for r in rounds) for k in methods}
    best = {k: min(r[k] for r in rounds) for k in methods}
    distort = interleaved_medians(
        {
            "closed": lambda: build_maps(K, piecewise, SIZE, new_camera=P, direction="distort"),
            "iterative": lambda: build_maps(K, iterative, SIZE, new_camera=P, direction="distort"),
        },
        repeat=3,
    )

    # Agreement: our r2r4 tables against OpenCV's; closed form against iterative.
    ref_x, ref_y = opencv(cv2.CV_32FC1)
    ours = build_maps(K, r2r4, SIZE, new_camera=P)
    v = ours.valid
    assert ours.map2 is not None
    err_cv = max(np.abs(ours.map1 - ref_x)[v].max(), np.abs(ours.map2 - ref_y)[v].max())
    closed = build_maps(K, piecewise, SIZE, new_camera=P, direction="distort")
    slow = build_maps(K, iterative, SIZE, new_camera=P, direction="distort")
    both = closed.valid & slow.valid
    assert closed.map2 is not None and slow.map2 is not None
    err_it = max(
        np.abs(closed.map1 - slow.map1)[both].max(), np.abs(closed.map2 - slow.map2)[both].max()
    )

    def ms(seconds: float) -> str:
        return f"{1e3 * seconds:.1f} ms"

    def row(label: str, ours: str, base: str) -> str:
        return (
            f"| {label} | {ms(median[base])} ({ms(best[base])}) | "
            f"{ms(median[ours])} ({ms(best[ours])}) | "
            f"**{median[ours] / median[base]:.2f}** ({best[ours] / best[base]:.2f}) |"
        )

    rows = [
        "| tables (1920x1080) | OpenCV: median (best) | ours: median (best) | "
        "ratio ours / OpenCV: median (best) |",
        "|---|---|---|---|",
        row("undistort, float32 (piecewise vs cv2 r2r4)", "ours_float", "cv_float"),
        row("undistort, fixed16 (piecewise vs cv2 r2r4)", "ours_fixed", "cv_fixed"),
        row("undistort, float32, first tables of a camera", "ours_cold", "cv_float"),
        row("undistort, float32, the same r2r4 lens", "ours_r2r4", "cv_float"),
    ]
    distort_rows = [
        "| distort tables, float32 | iterative inverse | closed form | ratio |",
        "|---|---|---|---|",
        f"| piecewise lens | {ms(distort['iterative'])} | {ms(distort['closed'])} | "
        f"**{distort['closed'] / distort['iterative']:.3f}** |",
    ]
    return "\n".join(
        [
            "## Remap tables (`calib.maps.build_maps`)",
            "",
            __doc__.split("\n\n", 1)[1].strip(),
            "",
            *rows,
            "",
            *distort_rows,
            "",
            f"Our r2r4 tables equal `cv2.initUndistortRectifyMap`'s to {err_cv:.1e} px on "
            "every valid entry; the closed-form and iterative distort tables agree to "
            f"{err_it:.1e} px. Ours include the validity mask, the ROI and the "
            "valid-radius check, which OpenCV's do not; the fixed16 tables come from the "
            "same kernel, bit-equal to `cv2.convertMaps` of the float32 ones. A camera's "
            "valid region (for the ROI and "
            "alpha) is traced on its first tables and kept for the next ones; the "
            "'first tables' row pays for it. "
            f"{ROUNDS} interleaved rounds (3 for the distort pair); numba threads: "
            f"{numba.get_num_threads()}.",
        ]
    )
