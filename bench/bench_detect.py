"""Target detection per 1280x960 image: ``Target.detect`` vs OpenCV's own detector call (issue 14).

One image per target kind is rendered by :func:`calib.simulate.render_targets`
through an ``r1r2`` lens (fx = fy = 1000, the board tilted and spanning ~60 % of
the image; blur 0.6 px, noise 2 grey levels). For each kind, ours (the
:class:`calib.targets.base.Target` interface: grey conversion, the OpenCV call,
ordering, ids and checks) and the bare OpenCV call it makes, with the same
parameters, take turns in interleaved rounds (bench.timing), alone and beside a
second CPU-bound process. The target: ours adds at most 20 %.
"""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np

from bench.timing import MODES, contention, interleaved, load_average, ms
from calib.models import make_model
from calib.simulate import render_targets, target_camera
from calib.targets import CharucoTarget, Target, make_target
from calib.targets.chessboard import SB_FLAGS
from calib.targets.circles import CircleGridTarget, blob_detector

SIZE = (1280, 960)
FOCAL = 1000.0
LENS = make_model("r1r2", {"k1": -0.06, "k2": -0.12})
#: Ours may cost at most this much more than the OpenCV call.
MAX_OVERHEAD = 0.20
ROUNDS = 9

TARGETS: dict[str, Target] = {
    "chessboard 9x6": make_target("chessboard", "9x6", 20.0),
    "charuco 12x9 DICT_5X5_100": make_target("charuco", "12x9", 20.0, 15.0, "DICT_5X5_100"),
    "circles 9x7": make_target("circles", "9x7", 20.0),
    "acircles 4x11": make_target("acircles", "4x11", 20.0),
}


def rendered(target: Target) -> np.ndarray:
    camera = target_camera(LENS, target, SIZE, FOCAL, views=3, fill=0.6)
    return render_targets(
        camera, target, views=[1], blur_sigma=0.6, noise_sigma=2.0, rng=np.random.default_rng(1)
    )[0]


def opencv_call(target: Target, gray: np.ndarray) -> Callable[[], object]:
    """The OpenCV call ``target.detect`` makes, with the same parameters."""
    if isinstance(target, CharucoTarget):
        detector = target.detector()
        return lambda: detector.detectBoard(gray)
    if target.kind == "chessboard":
        return lambda: cv2.findChessboardCornersSB(gray, target.pattern, flags=SB_FLAGS)
    assert isinstance(target, CircleGridTarget)
    h, w = gray.shape
    blobs, flags = blob_detector((w, h)), target.flags
    return lambda: cv2.findCirclesGrid(gray, target.pattern, flags=flags, blobDetector=blobs)


def run() -> str:
    rows = [
        "| target | condition | ours (median) | OpenCV call (median) | ratio | points found |",
        "|---|---|---|---|---|---|",
    ]
    worst = 0.0
    for label, target in TARGETS.items():
        gray = rendered(target)
        det = target.detect(gray, label)
        if det.corners is None:
            raise RuntimeError(f"{label}: not detected in the rendered image ({det.reason})")
        found = f"{len(det.corners)} of {len(target.object_points())}"
        methods = {
            "ours": lambda t=target, g=gray: t.detect(g),
            "opencv": opencv_call(target, gray),
        }
        for mode in MODES:
            with contention(mode != MODES[0]):
                t = interleaved(methods, ROUNDS)
            ratio = t["ours"].median / t["opencv"].median
            worst = max(worst, ratio)
            rows.append(
                f"| {label} | {mode} | {ms(t['ours'].median)} | {ms(t['opencv'].median)} "
                f"| {ratio:.3f} | {found} |"
            )
    verdict = "met" if worst <= 1.0 + MAX_OVERHEAD else "NOT met"
    return "\n".join(
        [
            "## Target detection (bench/bench_detect.py)",
            "",
            f"One rendered {SIZE[0]}x{SIZE[1]} image per target (r1r2 lens, fx = {FOCAL:g} px, "
            "blur 0.6 px, noise 2 grey levels). `Target.detect` (grey conversion, the OpenCV "
            "call, ids, ordering and checks) against the bare OpenCV call it makes with the same "
            f"parameters, interleaved over {ROUNDS} rounds. Target: ours adds at most "
            f"{100 * MAX_OVERHEAD:.0f} % (ratio <= {1 + MAX_OVERHEAD:.2f}); largest ratio "
            f"{worst:.3f}: {verdict}.",
            "",
            *rows,
            "",
            f"Load average before the last run: {load_average()}.",
        ]
    )


if __name__ == "__main__":
    print(run())
