"""Detection on several threads (calib.targets.views.detect_images, calib.parallel.map_bounded).

The reference is the same detection on one thread: every detection, its order and
its reason must be the same; lazy sources are decoded when their turn comes, at most
``workers`` at once.
"""

from __future__ import annotations

import threading
import time

import cv2
import numpy as np
import pytest

from calib.errors import InvalidInputError
from calib.models import make_model
from calib.parallel import map_bounded
from calib.simulate import chessboard_camera, render_chessboards
from calib.targets import ChessboardTarget, decode_image, detect_images

BOARD = ChessboardTarget((9, 6), 25.0)


@pytest.fixture(scope="module")
def pngs() -> list[tuple[str, bytes]]:
    camera = chessboard_camera(make_model("r2r4", {"k1": -0.1, "k2": 0.02}), views=3)
    images = [*render_chessboards(camera, (9, 6), 25.0, blur_sigma=0.5)]
    images.append(np.full((480, 640), 200, np.uint8))  # no board
    return [(f"v{i}.png", cv2.imencode(".png", im)[1].tobytes()) for i, im in enumerate(images)]


def test_threads_find_what_one_thread_finds_in_input_order(pngs) -> None:
    decoded = [(n, decode_image(b, n)) for n, b in pngs]
    one = detect_images(decoded, BOARD, workers=1)
    stages: list[tuple[str, float]] = []
    many = detect_images(
        [(n, lambda b=b, n=n: decode_image(b, n)) for n, b in pngs],
        BOARD,
        lambda stage, f: stages.append((stage, f)),
        workers=3,
    )
    assert [d.name for d in many] == [n for n, _ in pngs]
    assert [d.reason for d in many] == [d.reason for d in one]
    assert one[-1].reason is not None and "not found" in one[-1].reason
    for a, b in zip(one, many, strict=True):
        if a.corners is not None:
            np.testing.assert_array_equal(a.corners, b.corners)
    # progress: one line per image as it is done, the fraction rising to 1
    done = [f for s, f in stages if s.startswith("detect ")]
    assert len(done) == len(pngs) and done == sorted(done) and done[-1] == 1.0


def test_at_most_workers_calls_under_way() -> None:
    lock, now, peak = threading.Lock(), [0], [0]

    def call(x: int) -> int:
        with lock:
            now[0] += 1
            peak[0] = max(peak[0], now[0])
        time.sleep(0.01)
        with lock:
            now[0] -= 1
        return x * x

    out = dict(map_bounded(call, list(range(12)), workers=3))
    assert out == {i: i * i for i in range(12)}
    assert 1 <= peak[0] <= 3


def test_an_undecodable_image_is_named(pngs) -> None:
    images = [(n, lambda b=b, n=n: decode_image(b, n)) for n, b in pngs]
    images.insert(1, ("broken.png", lambda: decode_image(b"not an image", "broken.png")))
    with pytest.raises(InvalidInputError, match=r"broken\.png"):
        detect_images(images, BOARD, workers=2)
