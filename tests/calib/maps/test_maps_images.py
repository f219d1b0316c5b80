"""Corrected and distorted images through cv2.remap: channels, depths, bands, interpolation, borders.

References and tolerances as in test_maps_opencv.py.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
import pytest

import calib.maps.remap as maps_module
from calib import Intrinsics
from calib.errors import ShapeError
from calib.maps import (
    INTERPOLATIONS,
    RemapTables,
    build_maps,
    distort_image,
    remap_image,
    undistort_image,
)
from calib.maps.remap import REMAP_BAND_PIXELS
from tests.support.lenses import mild_model
from tests.support.maps import SIZE, K, xy


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32])
@pytest.mark.parametrize("channels", [None, 1, 3, 4, 5])
def test_undistort_image_any_channels_and_depth(dtype: type, channels: int | None) -> None:
    rng = np.random.default_rng(0)
    shape = (SIZE[1], SIZE[0]) if channels is None else (SIZE[1], SIZE[0], channels)
    image: np.ndarray = (rng.random(shape) * 200).astype(dtype)
    model = mild_model("piecewise")
    out = undistort_image(image, K, model, alpha=0.5)
    assert out.shape == image.shape and out.dtype == image.dtype
    t = build_maps(K, model, SIZE, alpha=0.5)
    first = image if channels is None else image[..., 0]
    ref = cv2.remap(np.ascontiguousarray(first), t.map1, t.map2, cv2.INTER_LINEAR)
    np.testing.assert_array_equal(out if channels is None else out[..., 0], ref)
    if channels == 5:
        ref4 = cv2.remap(np.ascontiguousarray(image[..., 4]), t.map1, t.map2, cv2.INTER_LINEAR)
        np.testing.assert_array_equal(out[..., 4], ref4)


@pytest.mark.parametrize("size", [(641, 479), (1920, 1080), (97, 1201)])
@pytest.mark.parametrize("map_type", ["float32", "float32x2", "fixed16"])
def test_remap_image_in_bands_gives_one_cv2_remaps_pixels(
    size: tuple[int, int], map_type: str
) -> None:
    """remap_image computes bands of rows on calib.parallel's threads; the reference is
    one cv2.remap call over the whole image, bit for bit, for every depth, channel
    count up to 4, interpolation and border mode (odd sizes: bands that do not divide
    the height, and a width under one band's 65535 pixels)."""
    w, h = size
    k = Intrinsics(0.6 * w, 0.0, 0.6 * w, (w - 1) / 2, (h - 1) / 2)
    tables = build_maps(k, mild_model("piecewise"), size, map_type=map_type, valid=False)
    rng = np.random.default_rng(w)
    for dtype, channels in [
        (np.uint8, 1),
        (np.uint8, 3),
        (np.uint8, 4),
        (np.uint16, 3),
        (np.float32, 1),
    ]:
        image = (rng.random((h, w, channels)) * 250).astype(dtype)
        if channels == 1:
            image = image[..., 0]
        for interpolation in INTERPOLATIONS.values():
            for border in (cv2.BORDER_CONSTANT, cv2.BORDER_REPLICATE, cv2.BORDER_REFLECT_101):
                ref = cv2.remap(
                    image, tables.map1, tables.map2, interpolation, borderMode=border, borderValue=9
                )
                out = remap_image(image, tables, interpolation, border, 9)
                assert out.dtype == image.dtype
                np.testing.assert_array_equal(
                    out, ref, err_msg=f"{dtype} x{channels} {interpolation} {border}"
                )


def test_remap_image_bands_stay_under_opencvs_own_split(monkeypatch: pytest.MonkeyPatch) -> None:
    """Each band is at most REMAP_BAND_PIXELS output pixels, so OpenCV runs it whole on
    the thread that took it, also for the widest image cv2.remap takes (32766 columns,
    two rows per band); tables whose map2 is None (one interleaved map) go through too."""
    calls: list[tuple[int, int]] = []
    real = maps_module.run_chunked

    def recording(kernel: Any, total: int, args: tuple[Any, ...], chunk: int, **kw: Any) -> None:
        assert kw == {"compiled": False}  # OpenCV's work: no numba, no workqueue lock
        calls.append((total, chunk))
        real(kernel, total, args, chunk, **kw)

    monkeypatch.setattr(maps_module, "run_chunked", recording)
    rng = np.random.default_rng(1)
    for w, h in [(1920, 1080), (32_000, 5)]:
        xy = np.dstack(
            np.meshgrid(
                np.arange(w, dtype=np.float32) * 0.999, np.arange(h, dtype=np.float32) + 0.25
            )
        )
        tables = RemapTables(xy, None, np.eye(3), (0, 0, w, h), None)
        image = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)
        ref = cv2.remap(image, xy, None, cv2.INTER_LINEAR)
        np.testing.assert_array_equal(remap_image(image, tables), ref)
    assert [total for total, _ in calls] == [1080, 5]
    for (_, chunk), width in zip(calls, (1920, 32_000), strict=True):  # the most rows that fit
        assert chunk * width <= REMAP_BAND_PIXELS < (chunk + 1) * width


@pytest.mark.parametrize("interpolation", [cv2.INTER_NEAREST, cv2.INTER_CUBIC, cv2.INTER_LANCZOS4])
def test_images_with_many_channels_take_every_interpolation(interpolation: int) -> None:
    # cv2.remap itself refuses more than 4 channels with cubic or Lanczos.
    rng = np.random.default_rng(3)
    image = rng.random((SIZE[1], SIZE[0], 7)).astype(np.float32)
    model = mild_model("opencv5")
    out = distort_image(image, K, model, alpha=0.2, interpolation=interpolation)
    t = build_maps(K, model, SIZE, alpha=0.2, direction="distort")
    for c in (0, 6):
        ref = cv2.remap(np.ascontiguousarray(image[..., c]), t.map1, t.map2, interpolation)
        np.testing.assert_array_equal(out[..., c], ref)


def test_distort_image_renders_a_straight_line_curved_and_back() -> None:
    model = mild_model("r2r4")
    ideal = np.zeros((SIZE[1], SIZE[0]), np.float32)
    ideal[60, :] = 1.0  # a straight horizontal line near the top
    raw = distort_image(ideal, K, model, new_camera=K.K, interpolation=cv2.INTER_LINEAR)
    rows = np.argmax(raw, axis=0)
    assert rows.max() - rows.min() > 5  # barrel distortion bends it
    back = undistort_image(raw, K, model, new_camera=K.K)
    assert abs(int(np.argmax(back[:, SIZE[0] // 2])) - 60) <= 1


def test_border_mode_and_value_are_used() -> None:
    image = np.full((SIZE[1], SIZE[0]), 50, np.uint8)
    model = mild_model("r2r4")
    t = build_maps(K, model, SIZE, alpha=1.0)
    # Sources more than a pixel outside: no image pixel takes part.
    far = (t.map1 < -1) | (t.map1 > SIZE[0]) | (xy(t)[1] < -1) | (xy(t)[1] > SIZE[1])
    assert far.sum() > 1000
    out = undistort_image(image, K, model, alpha=1.0, border_value=7)
    assert (out[far] == 7).all()
    out = undistort_image(image, K, model, alpha=1.0, border_mode=cv2.BORDER_REPLICATE)
    assert (out == 50).all()


def test_rejects_bad_images() -> None:
    model = mild_model("r2r4")
    with pytest.raises(ShapeError, match="float64"):
        undistort_image(np.zeros((4, 4)), K, model)
    with pytest.raises(ShapeError, match="shape"):
        undistort_image(np.zeros(4, np.uint8), K, model)
