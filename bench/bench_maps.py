"""Building cv2.remap tables on a 1920x1080 camera (issues 4 and 16).

Camera fx = fy = 1000, principal point at the centre, new camera matrix = A.
OpenCV builds its tables for the `r2r4` lens k = (-0.3, 0.1); ours are built
for that lens and for every other purely radial model of the registry fitted
to it (least squares on f(r) up to the image corner, tests.support.lenses.similar).
Every comparison is interleaved (bench.timing) and run twice: alone, and
beside a second process spinning on one CPU. The distort tables (raw pixel ->
ideal pixel) of the piecewise lens are built with its closed-form inverse and
with the same lens through the generic iterative solver, which is what a
model without a closed form costs.
"""

from __future__ import annotations

import itertools
import tracemalloc
from typing import Any

import cv2
import numpy as np

from bench.timing import (
    MODES,
    Timing,
    contention,
    interleaved,
    interleaved_medians,
    load_average,
    ms,
)
from calib import Intrinsics
from calib.maps import TABLE_POOL, RemapTables, build_maps, remap_image
from calib.models.base import LensModel
from calib.models.piecewise import Piecewise
from calib.parallel import threads
from tests.support.lenses import HD, HD_SIZE, reference_lenses

K, SIZE = HD, HD_SIZE
ROUNDS = 21
#: Targets of issue 16: ours / OpenCV (median) and our best time.
RATIO_TARGET = 0.5
BEST_TARGET_S = 3e-3
MEMORY_TARGET = 1.3


class IterativePiecewise(Piecewise):
    """The piecewise lens with its closed-form inverse switched off (generic solver)."""

    closed_form_inverse = False


def _opencv(dist: np.ndarray, m1type: int) -> tuple[np.ndarray, np.ndarray]:
    return cv2.initUndistortRectifyMap(K.K, dist, None, K.K, SIZE, m1type)


def _nbytes(tables: RemapTables) -> int:
    return sum(a.nbytes for a in (tables.map1, tables.map2, tables.valid) if a is not None)


def peak_memory_ratio(model: LensModel, map_type: str) -> tuple[float, int]:
    """Peak traced allocation while building one set of tables, over the tables' own bytes."""
    build_maps(K, model, SIZE, new_camera=K.K, map_type=map_type)  # type: ignore[arg-type]
    TABLE_POOL.clear()  # the traced build allocates its tables (no dropped ones to reuse)
    tracemalloc.start()
    try:
        tables = build_maps(K, model, SIZE, new_camera=K.K, map_type=map_type)  # type: ignore[arg-type]
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return peak / _nbytes(tables), _nbytes(tables)


def _timed(lenses: dict[str, LensModel], dist: np.ndarray) -> dict[str, Timing]:
    # The given arrays are the caller's own (not from the table pool).
    reused: dict[str, RemapTables] = {}
    for k, m in lenses.items():
        for mt in ("float32", "fixed16"):
            t = build_maps(K, m, SIZE, new_camera=K.K, map_type=mt, valid=False)
            given = (np.empty_like(t.map1), np.empty_like(t.map2))
            reused[f"{k}_{mt}"] = build_maps(
                K, m, SIZE, new_camera=K.K, map_type=mt, map1=given[0], map2=given[1], valid=False
            )
    methods: dict[str, Any] = {
        "cv_float32": lambda: _opencv(dist, cv2.CV_32FC1),
        "cv_fixed16": lambda: _opencv(dist, cv2.CV_16SC2),
    }
    for key, model in lenses.items():
        for map_type in ("float32", "fixed16"):
            # OpenCV's outputs (map1, map2; ours add the ROI), then ours with the mask too.
            methods[f"{key}_{map_type}"] = lambda m=model, mt=map_type: build_maps(
                K, m, SIZE, new_camera=K.K, map_type=mt, valid=False
            )
            methods[f"{key}_{map_type}_mask"] = lambda m=model, mt=map_type: build_maps(
                K, m, SIZE, new_camera=K.K, map_type=mt
            )
            t = reused[f"{key}_{map_type}"]
            methods[f"{key}_{map_type}_out"] = lambda m=model, mt=map_type, t=t: build_maps(
                K, m, SIZE, new_camera=K.K, map_type=mt, map1=t.map1, map2=t.map2, valid=False
            )
            methods[f"{key}_{map_type}_new"] = lambda m=model, mt=map_type, t=t: build_maps(
                K,
                m,
                SIZE,
                new_camera=K.K,
                map_type=mt,
                map1=np.empty_like(t.map1),
                map2=np.empty_like(t.map2),
                valid=False,
            )
    fresh = itertools.count(1)
    piecewise = lenses["piecewise"]

    def first_tables_of_a_camera() -> object:
        """A camera not seen before (its valid region is traced, not cached)."""
        K_new = Intrinsics(K.alpha, K.gamma, K.beta, K.u0 + 1e-9 * next(fresh), K.v0)
        return build_maps(K_new, piecewise, SIZE, new_camera=K.K, valid=False)

    methods["cold"] = first_tables_of_a_camera
    return interleaved(methods, rounds=ROUNDS, warmup=2)


def _remap_timed(tables: RemapTables) -> dict[str, Timing]:
    """A 1920x1080 colour image through cached float32 tables: remap_image, one cv2.remap."""
    image = np.random.default_rng(4).integers(0, 256, (SIZE[1], SIZE[0], 3), dtype=np.uint8)
    ours = remap_image(image, tables)
    assert np.array_equal(ours, cv2.remap(image, tables.map1, tables.map2, cv2.INTER_LINEAR))
    return interleaved(
        {
            "cv": lambda: cv2.remap(image, tables.map1, tables.map2, cv2.INTER_LINEAR),
            "ours": lambda: remap_image(image, tables),
        },
        ROUNDS,
    )


def run() -> str:
    reference, lenses = reference_lenses()
    dist = reference.opencv_coefficients()
    assert dist is not None
    lines = [
        "## Remap tables (`calib.maps.build_maps`)",
        "",
        __doc__.split("\n\n", 1)[1].strip(),
        "",
    ]
    verdicts: list[str] = []
    cached = build_maps(K, lenses["piecewise"], SIZE, new_camera=K.K, valid=False)
    remaps: list[str] = []
    for mode in MODES:
        with contention(mode != MODES[0]):
            load = load_average()
            t = _timed(lenses, dist)
            r = _remap_timed(cached)
        remaps.append(
            f"| {mode} | {ms(r['cv'].median)} ({ms(r['cv'].best)}) | {ms(r['ours'].median)} "
            f"({ms(r['ours'].best)}) | {r['ours'].median / r['cv'].median:.2f} |"
        )
        lines += [
            f"### {mode} (load average before: {load})",
            "",
            "| tables (1920x1080) | OpenCV: median (best) | ours: median (best) | "
            "ours into given arrays: median (best) | ours into new arrays: median (ratio) | "
            "ratio ours / OpenCV: median (best) | "
            "CPU ours / OpenCV | ours + mask: median (ratio, CPU ratio) |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for key in lenses:
            for map_type in ("float32", "fixed16"):
                base, ours, out, new, mask = (
                    t[f"cv_{map_type}"],
                    t[f"{key}_{map_type}"],
                    t[f"{key}_{map_type}_out"],
                    t[f"{key}_{map_type}_new"],
                    t[f"{key}_{map_type}_mask"],
                )
                ratio = ours.median / base.median
                lines.append(
                    f"| undistort, {map_type}, {lenses[key].id} ({key}) | {ms(base.median)} "
                    f"({ms(base.best)}) | {ms(ours.median)} ({ms(ours.best)}) | "
                    f"{ms(out.median)} ({ms(out.best)}) | {ms(new.median)} "
                    f"({new.median / base.median:.2f}) | **{ratio:.2f}** "
                    f"({ours.best / base.best:.2f}) | {ours.cpu_median / base.cpu_median:.2f} | "
                    f"{ms(mask.median)} ({mask.median / base.median:.2f}, "
                    f"{mask.cpu_median / base.cpu_median:.2f}) |"
                )
                verdicts.append(
                    f"{mode}, {key} {map_type}: ratio {ratio:.2f} "
                    f"({'met' if ratio <= RATIO_TARGET else 'NOT met'}), best {ms(ours.best)} "
                    f"({'met' if ours.best <= BEST_TARGET_S else 'NOT met'})"
                )
        cold = t["cold"]
        lines += [
            f"| undistort, float32, first tables of a camera (piecewise) | "
            f"{ms(t['cv_float32'].median)} | {ms(cold.median)} ({ms(cold.best)}) | - | - | "
            f"**{cold.median / t['cv_float32'].median:.2f}** | - | - |",
            "",
        ]

    # Exactness: our r2r4 tables against OpenCV's; fixed16 bit-equal to cv2.convertMaps.
    ref_x, ref_y = _opencv(dist, cv2.CV_32FC1)
    ours = build_maps(K, reference, SIZE, new_camera=K.K)
    v = ours.valid
    assert ours.map2 is not None
    err_cv = max(np.abs(ours.map1 - ref_x)[v].max(), np.abs(ours.map2 - ref_y)[v].max())
    for model in lenses.values():
        f = build_maps(K, model, SIZE, new_camera=K.K)
        fx = build_maps(K, model, SIZE, new_camera=K.K, map_type="fixed16")
        c1, c2 = cv2.convertMaps(f.map1, f.map2, cv2.CV_16SC2)
        assert np.array_equal(fx.map1, c1) and np.array_equal(fx.map2, c2), model

    memory = []
    for key, model in lenses.items():
        for map_type in ("float32", "fixed16"):
            ratio, size = peak_memory_ratio(model, map_type)
            memory.append(
                f"| {key}, {map_type} | {size / 2**20:.1f} MiB | **{ratio:.3f}** | "
                f"{'met' if ratio <= MEMORY_TARGET else 'NOT met'} |"
            )

    piecewise = lenses["piecewise"]
    iterative = IterativePiecewise(piecewise.params, **piecewise.options)
    distort = interleaved_medians(
        {
            "closed": lambda: build_maps(K, piecewise, SIZE, new_camera=K.K, direction="distort"),
            "iterative": lambda: build_maps(
                K, iterative, SIZE, new_camera=K.K, direction="distort"
            ),
        },
        repeat=1,
    )
    closed = build_maps(K, piecewise, SIZE, new_camera=K.K, direction="distort")
    slow = build_maps(K, iterative, SIZE, new_camera=K.K, direction="distort")
    both = closed.valid & slow.valid
    assert closed.map2 is not None and slow.map2 is not None
    err_it = max(
        np.abs(closed.map1 - slow.map1)[both].max(), np.abs(closed.map2 - slow.map2)[both].max()
    )
    return "\n".join(
        [
            *lines,
            f"Targets (issue 16): ours / OpenCV <= {RATIO_TARGET} (median) and ours <= "
            f"{ms(BEST_TARGET_S)} (best), in both modes:",
            "",
            *(f"- {v}" for v in verdicts),
            "",
            "Peak memory of building one set of tables (tracemalloc peak during the call "
            "over the bytes of map1 + map2 + valid):",
            "",
            "| tables | size | peak / size | target <= 1.3 |",
            "|---|---|---|---|",
            *memory,
            "",
            "Remapping a 1920x1080 colour image (uint8) through cached float32 tables of the "
            "piecewise lens, bilinear: one `cv2.remap` call (OpenCV's thread pool) against "
            "`calib.maps.remap_image` (bands of rows on calib.parallel's threads; the same "
            f"pixels, checked here), {ROUNDS} interleaved rounds:",
            "",
            "| mode | cv2.remap: median (best) | remap_image: median (best) | ratio |",
            "|---|---|---|---|",
            *remaps,
            "",
            "| distort tables, float32 | iterative inverse | closed form | ratio |",
            "|---|---|---|---|",
            f"| piecewise lens | {ms(distort['iterative'])} | {ms(distort['closed'])} | "
            f"**{distort['closed'] / distort['iterative']:.3f}** |",
            "",
            f"Our r2r4 tables equal `cv2.initUndistortRectifyMap`'s to {err_cv:.1e} px on "
            "every valid entry; every lens's fixed16 tables are bit-equal to `cv2.convertMaps` "
            "of its float32 ones (checked here); the closed-form and iterative distort tables "
            f"agree to {err_it:.1e} px. What each side produces: OpenCV map1 and map2; "
            "ours (the ratio columns) map1, map2 and the valid-pixel ROI, with the "
            "valid-radius check (`build_maps(..., valid=False)`); 'ours + mask' also the "
            "validity mask (`valid`, 2 MB of bool), which OpenCV does not make. 'Into given "
            "arrays' writes map1 and map2 into the arrays of an earlier call (OpenCV's "
            "map1/map2 arguments); 'into new arrays' into arrays the caller allocates anew "
            "for every call (`np.empty`), so every call pays the first touch of fresh pages, "
            "as OpenCV's calls may. Ours (the ratio column) allocates from `calib.maps.pool`, "
            "which hands out the memory of dropped tables again (the bench drops every "
            "result, as a server does once a table is serialised or evicted). "
            "A camera's valid region (for the ROI "
            "and alpha) is traced on its first tables and kept; the 'first tables' row pays "
            f"for it. {ROUNDS} interleaved rounds per mode (1 for the distort pair); threads: "
            f"{threads()} (ours), {cv2.getNumThreads()} (OpenCV). The CPU column is process CPU "
            "time (all threads), which load on the machine does not inflate as it does wall "
            "time.",
        ]
    )
