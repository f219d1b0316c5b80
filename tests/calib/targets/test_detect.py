"""Chessboard detection, board points and image loading."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from calib.errors import InvalidInputError
from calib.models import make_model
from calib.simulate import chessboard_camera, render_chessboards
from calib.targets import (
    ChessboardTarget,
    Detection,
    board_points,
    decode_image,
    load_image,
    parse_pattern,
)

PATTERN = (9, 6)
SQUARE = 25.0
BOARD = ChessboardTarget(PATTERN, SQUARE)


@pytest.fixture(scope="module")
def rendered() -> tuple[object, list[np.ndarray]]:
    truth = make_model("piecewise", {"f1": 0.97, "d1": -0.1, "f2": 0.9}, r2=0.7)
    camera = chessboard_camera(truth, PATTERN, SQUARE, views=4)
    return camera, render_chessboards(camera, PATTERN, SQUARE, blur_sigma=0.6)


def _match_order(found: np.ndarray, exact: np.ndarray) -> np.ndarray:
    """The detector may start from either end of the board: align to the exact order."""
    forward = np.abs(found - exact).max()
    backward = np.abs(found[::-1] - exact).max()
    return found if forward <= backward else found[::-1]


def test_board_points_row_major_in_square_units() -> None:
    pts = board_points((3, 2), 10.0)
    assert pts.shape == (6, 3)
    assert pts.tolist() == [[0, 0, 0], [10, 0, 0], [20, 0, 0], [0, 10, 0], [10, 10, 0], [20, 10, 0]]


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan")])
def test_board_points_rejects_bad_square_size(bad: float) -> None:
    with pytest.raises(InvalidInputError, match="square size"):
        board_points((9, 6), bad)


def test_parse_pattern() -> None:
    assert parse_pattern("9x6") == (9, 6)
    assert parse_pattern(" 7 X 5 ") == (7, 5)


@pytest.mark.parametrize("text", ["9", "9x", "x6", "9x6x2", "ninexsix", "1x6", "-9x6"])
def test_parse_pattern_rejects(text: str) -> None:
    with pytest.raises(InvalidInputError, match="pattern"):
        parse_pattern(text)


def test_load_image_missing_file_names_it(tmp_path) -> None:
    path = tmp_path / "missing.png"
    with pytest.raises(InvalidInputError, match=r"missing\.png"):
        load_image(path)


def test_rejects_corrupt_jpeg(tmp_path) -> None:
    ok, buf = cv2.imencode(".jpg", np.full((40, 40), 128, np.uint8))
    assert ok
    path = tmp_path / "broken.jpg"
    path.write_bytes(buf.tobytes()[:20])  # header only: not decodable
    with pytest.raises(InvalidInputError, match=r"broken\.jpg"):
        load_image(path)


def test_decode_image_rejects_empty_and_garbage() -> None:
    with pytest.raises(InvalidInputError, match=r"upload\.png"):
        decode_image(b"", "upload.png")
    with pytest.raises(InvalidInputError, match=r"notes\.txt"):
        decode_image(b"hello, not an image", "notes.txt")


def test_decode_image_colour_to_gray() -> None:
    bgr = np.zeros((10, 12, 3), np.uint8)
    bgr[..., 2] = 255
    _, buf = cv2.imencode(".png", bgr)
    gray = decode_image(buf.tobytes(), "red.png")
    assert gray.shape == (10, 12) and gray.dtype == np.uint8


def test_detects_rendered_board_to_subpixel(rendered) -> None:
    camera, images = rendered
    for image, exact in zip(images, camera.project(), strict=True):
        det = BOARD.detect(image, "synthetic")
        assert det.ok and det.reason is None
        assert det.image_size == (640, 480)
        assert det.corners is not None and det.corners.shape == (54, 2)
        # Rendering is exact up to anti-aliasing (2x2 supersampling) and blur; on
        # such boards the detector's corners scatter by ~0.04 px RMS (measured
        # 0.02-0.05, largest 0.1-0.2 px), with no systematic offset: a half-pixel
        # convention error would show as a bias of 0.5 px.
        err = _match_order(det.corners, exact) - exact
        assert np.sqrt(np.mean(err**2)) < 0.06
        assert np.abs(err).max() < 0.3
        assert np.abs(err.mean(axis=0)).max() < 0.03


def test_reports_missing_board() -> None:
    det = BOARD.detect(np.full((120, 160), 200, np.uint8), "blank.png")
    assert not det.ok
    assert det.corners is None
    assert det.reason is not None and "9x6" in det.reason
    assert det.image_size == (160, 120)


def test_wrong_pattern_is_rejected(rendered) -> None:
    _, images = rendered
    det = ChessboardTarget((9, 7), SQUARE).detect(images[0], "v0")
    assert not det.ok


def test_detection_dict_round_trip(rendered) -> None:
    _, images = rendered
    det = BOARD.detect(images[1], "v1")
    back = Detection.from_dict(det.to_dict())
    assert back.name == "v1" and back.image_size == det.image_size
    assert back.corners is not None and det.corners is not None
    np.testing.assert_array_equal(back.corners, det.corners)
    missing = Detection("x", (4, 3), None, "not found")
    assert Detection.from_dict(missing.to_dict()) == missing


def test_rejects_non_image_array() -> None:
    with pytest.raises(InvalidInputError, match="shape"):
        BOARD.detect(np.zeros((2, 2, 2, 2)), "odd")


@pytest.mark.realdata
def test_finds_all_13_opencv_left_boards(shared_data) -> None:
    paths = sorted((shared_data / "opencv-left").glob("left*.jpg"))
    assert len(paths) == 13
    for path in paths:
        det = BOARD.detect(load_image(path), path.name)
        assert det.ok, f"{path.name}: {det.reason}"


def test_falls_back_to_classic_detector_with_subpixel(rendered, monkeypatch) -> None:
    camera, images = rendered
    monkeypatch.setattr(cv2, "findChessboardCornersSB", lambda *a, **k: (False, None))
    det = BOARD.detect(images[0], "fallback")
    assert det.ok and det.corners is not None
    err = _match_order(det.corners, camera.project()[0]) - camera.project()[0]
    # findChessboardCorners + cornerSubPix: sub-pixel, though less accurate than the
    # sector detector on these boards (measured 0.03-0.10 px RMS over the poses).
    assert np.sqrt(np.mean(err**2)) < 0.15
