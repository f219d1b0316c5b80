"""Remap tables of every model: inverse pairs, map types, strong distortion, validation, caller arrays, random lenses.

References and tolerances as in test_maps_opencv.py.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from calib import Intrinsics, make_model, project_points, undistort_points
from calib.errors import InvalidInputError, InvalidParameterError, ShapeError
from calib.maps import OUTSIDE, RemapTables, build_maps, optimal_new_camera
from calib.models import MODELS, LensModel
from calib.models.base import RadialModel
from tests.support.lenses import HD, HD_SIZE, MILD, mild_model
from tests.support.maps import (
    K_SMALL,
    ROLL,
    ROTATION,
    SIZE,
    SIZE_SMALL,
    K,
    bilinear,
    every_pixel,
    opencv_coefficients,
    xy,
)

#: A camera with skew, which OpenCV's tables ignore and ours do not.
K_SKEW = Intrinsics(520.0, 3.5, 515.0, 322.3, 236.8)


@pytest.mark.parametrize("model_id", sorted(MODELS))
@pytest.mark.parametrize("alpha", [0.0, 0.6])
@pytest.mark.parametrize("camera", [K, K_SKEW], ids=["K", "skewed"])
def test_tables_agree_with_the_point_transforms(
    model_id: str, alpha: float, camera: Intrinsics
) -> None:
    # Each entry, pushed back through the other direction's point transform
    # (model.undistort / model.distort, in float64), returns to its pixel.
    model = mild_model(model_id)
    und = build_maps(camera, model, SIZE, alpha=alpha, R=ROTATION)
    P = und.camera_matrix
    qx, qy = every_pixel(SIZE)
    raw = np.stack([und.map1, xy(und)[1]], axis=-1)[und.valid].astype(float)
    back = undistort_points(raw, camera, model, R=ROTATION, P=P)
    np.testing.assert_allclose(back, np.stack([qx, qy], axis=-1)[und.valid], atol=1e-3, rtol=0)
    # The distort table for a 3x4 new camera matrix (its first three columns count).
    P34 = np.hstack([P, [[5.0], [1.0], [0.0]]])
    dis = build_maps(camera, model, SIZE, new_camera=P34, R=ROTATION, direction="distort")
    ideal = np.stack([dis.map1, xy(dis)[1], np.ones(dis.map1.shape)], axis=-1)[dis.valid]
    rays = ideal.astype(float) @ np.linalg.inv(P @ ROTATION).T
    forward = project_points(rays, np.eye(3), np.zeros(3), camera, model)
    np.testing.assert_allclose(forward, np.stack([qx, qy], axis=-1)[dis.valid], atol=1e-3, rtol=0)


@pytest.mark.parametrize("model_id", sorted(MODELS))
@pytest.mark.parametrize("alpha", [0.0, 0.6])
def test_undistort_and_distort_maps_are_inverse(model_id: str, alpha: float) -> None:
    # Table against table: the distort table is sampled off-grid by bilinear
    # interpolation, which on these lenses adds up to 1.3e-3 px near the corners
    # (an eighth of the table's second difference); 2e-3 px covers it, and the
    # exact check above holds each table to 1e-3 px.
    model = mild_model(model_id)
    und = build_maps(K, model, SIZE, alpha=alpha)
    dis = build_maps(K, model, SIZE, new_camera=und.camera_matrix, direction="distort")
    qx, qy = every_pixel(SIZE)
    for there, back in ((und, dis), (dis, und)):
        x, y = there.map1.astype(float), xy(there)[1].astype(float)
        inside = there.valid & (x <= SIZE[0] - 1) & (y <= SIZE[1] - 1)
        # Only where the four entries of the other table around the position are valid.
        around = bilinear(back.valid.astype(float), x[inside], y[inside]) == 1.0
        assert around.mean() > 0.99
        back_x = bilinear(back.map1, x[inside], y[inside])[around]
        back_y = bilinear(xy(back)[1], x[inside], y[inside])[around]
        np.testing.assert_allclose(back_x, qx[inside][around], atol=2e-3, rtol=0)
        np.testing.assert_allclose(back_y, qy[inside][around], atol=2e-3, rtol=0)


@pytest.mark.parametrize("model_id", sorted(MODELS))
@pytest.mark.parametrize("direction", ["undistort", "distort"])
@pytest.mark.parametrize("rotate", [False, True])
def test_roi_is_all_valid(model_id: str, direction: str, rotate: bool) -> None:
    model = mild_model(model_id)
    R = ROTATION if rotate else None
    for alpha in (0.0, 0.5, 1.0):
        t = build_maps(K, model, SIZE, alpha=alpha, R=R, direction=direction)  # type: ignore[arg-type]
        x, y, w, h = t.roi
        assert w > 0.8 * SIZE[0] and h > 0.8 * SIZE[1]
        assert t.valid[y : y + h, x : x + w].all()
    if direction == "undistort":
        # alpha = 0 with a rotation still makes every output pixel valid.
        assert build_maps(K, model, SIZE, alpha=0.0, R=R).valid.all()


def test_map_types_have_opencv_layouts() -> None:
    model = mild_model("piecewise")
    f = build_maps(K, model, SIZE, alpha=0.5)
    f2 = build_maps(K, model, SIZE, alpha=0.5, map_type="float32x2")
    fx = build_maps(K, model, SIZE, alpha=0.5, map_type="fixed16")
    assert f.map1.dtype == np.float32 and f.map1.shape == (SIZE[1], SIZE[0])
    assert f.map2 is not None and f.map2.dtype == np.float32 and f.map2.shape == f.map1.shape
    assert f2.map2 is None and f2.map1.shape == (SIZE[1], SIZE[0], 2)
    np.testing.assert_array_equal(f2.map1[..., 0], f.map1)
    np.testing.assert_array_equal(f2.map1[..., 1], f.map2)
    ref1, ref2 = cv2.convertMaps(f.map1, f.map2, cv2.CV_16SC2)
    np.testing.assert_array_equal(fx.map1, ref1)
    np.testing.assert_array_equal(fx.map2, ref2)
    assert fx.map1.dtype == np.int16 and fx.map2 is not None and fx.map2.dtype == np.uint16
    for t in (f2, fx):
        np.testing.assert_array_equal(t.valid, f.valid)
        np.testing.assert_array_equal(t.camera_matrix, f.camera_matrix)
        assert t.roi == f.roi


def test_fixed16_remaps_like_float32() -> None:
    # A smooth image, so that the 1/32 px position grid of fixed16 shows as a
    # bounded value change: at most (|d/dx| + |d/dy|) / 64.
    yy, xx = np.mgrid[0 : SIZE[1], 0 : SIZE[0]]
    image = (127 + 60 * np.sin(xx / 17.0) * np.cos(yy / 23.0)).astype(np.float32)
    model = mild_model("r2r4")
    f = build_maps(K, model, SIZE, alpha=0.4)
    fx = build_maps(K, model, SIZE, alpha=0.4, map_type="fixed16")
    a = cv2.remap(image, f.map1, f.map2, cv2.INTER_LINEAR)
    b = cv2.remap(image, fx.map1, fx.map2, cv2.INTER_LINEAR)
    bound = (60 / 17 + 60 / 23) / 64
    assert np.abs(a - b)[f.valid].max() <= bound + 1e-3
    assert np.abs(a - b)[f.valid].mean() < bound / 4


#: r2r4 k = (-0.45, 0.25) on HD: r f(r) keeps increasing, but OpenCV's five
#: fixed-point iterations are off by about 100 px in the corners (model.md 3).
STRONG_R2R4: tuple[dict[str, float], dict[str, Any]] = ({"k1": -0.45, "k2": 0.25}, {})


#: A piecewise fit whose last segment turns over inside the image: r f(r)
#: peaks at r = 0.96 while the corner is at r_d = 1.1.
TURNING_PIECEWISE: tuple[dict[str, float], dict[str, Any]] = (
    {"f1": 0.93, "d1": -0.25, "f2": 0.62},
    {"r2": 0.9},
)


def strong_lenses() -> list[LensModel]:
    return [
        make_model("r2r4", STRONG_R2R4[0]),
        make_model("piecewise", TURNING_PIECEWISE[0], **TURNING_PIECEWISE[1]),
    ]


def ray_radii(P: np.ndarray) -> np.ndarray:
    """Undistorted radius of every output pixel's ray (R = identity)."""
    qx, qy = every_pixel(HD_SIZE)
    xy = np.linalg.solve(P[:2, :2], np.stack([qx - P[0, 2], qy - P[1, 2]]).reshape(2, -1)).T
    return np.hypot(xy[:, 0], xy[:, 1]).reshape(qx.shape)


@pytest.mark.parametrize("model", strong_lenses(), ids=lambda m: m.id)
@pytest.mark.parametrize("alpha", [0.0, 0.5, 1.0])
def test_strong_distortion_never_folds_corners(model: LensModel, alpha: float) -> None:
    t = build_maps(HD, model, HD_SIZE, alpha=alpha)
    # Along every row and column the valid sources move monotonically: no fold.
    for table, axis in zip(xy(t), (1, 0), strict=True):
        steps = np.diff(table.astype(float), axis=axis)
        both = np.logical_and(
            t.valid[:, 1:] if axis == 1 else t.valid[1:],
            t.valid[:, :-1] if axis == 1 else t.valid[:-1],
        )
        assert (steps[both] > 0).all()
    # Every valid entry is the forward model of its ray (the one pre-image).
    r = ray_radii(t.camera_matrix)
    assert (r[t.valid] <= model.valid_radius() * (1 + 1e-12)).all()
    if alpha == 0.0:
        assert t.valid.all()
    if alpha == 1.0:
        # Every raw pixel with a pre-image is kept.
        d = build_maps(HD, model, HD_SIZE, new_camera=t.camera_matrix, direction="distort")
        _, ok = model.undistort(HD.normalized_from_pixels(np.stack(every_pixel(HD_SIZE), axis=-1)))
        np.testing.assert_array_equal(d.valid, ok)


@pytest.mark.parametrize(
    "model", [*(mild_model(m) for m in sorted(MODELS)), *strong_lenses()], ids=lambda m: m.id
)
@pytest.mark.parametrize("direction", ["undistort", "distort"])
@pytest.mark.parametrize("rotate", ["none", "roll", "tilt"])
def test_fixed16_is_cv2_convert_maps_of_float32(
    model: LensModel, direction: str, rotate: str
) -> None:
    # Bit for bit, border entries included (the fused undistort kernel writes
    # fixed16 itself, in 1/32 px, with piecewise rows split into runs of one
    # segment unless tilted; the other paths go through cv2.convertMaps).
    R = {"none": None, "roll": ROLL, "tilt": ROTATION}[rotate]
    args: dict[str, Any] = {"alpha": 1.0, "R": R, "direction": direction}
    f = build_maps(K, model, SIZE, **args)
    fx = build_maps(K, model, SIZE, map_type="fixed16", **args)
    ref1, ref2 = cv2.convertMaps(*xy(f), cv2.CV_16SC2)
    np.testing.assert_array_equal(fx.map1, ref1)
    np.testing.assert_array_equal(fx.map2, ref2)
    np.testing.assert_array_equal(fx.valid, f.valid)


def test_a_lens_turning_over_in_its_first_segment() -> None:
    # r f(r) peaks at r = 0.73, before the knot at 0.8: the second segment's
    # knot lies beyond the valid radius and must not steer the inverse.
    model = make_model("piecewise", {"f1": 0.55, "d1": -0.9, "f2": 0.5}, r2=1.6)
    assert isinstance(model, RadialModel)
    assert model.valid_radius() < model.knots[0]
    d = build_maps(K_SMALL, model, SIZE_SMALL, new_camera=K_SMALL.K, direction="distort")
    grid = np.stack(every_pixel(SIZE_SMALL), axis=-1)
    inside, band = has_pre_image(model, K_SMALL, grid)
    assert inside.mean() > 0.5
    has_source = d.map1 != OUTSIDE
    np.testing.assert_array_equal(has_source[~band], inside[~band])
    ideal = np.stack([*xy(d), np.ones(d.map1.shape)], axis=-1)[has_source].astype(float)
    rays = ideal @ np.linalg.inv(K_SMALL.K).T
    forward = project_points(rays, np.eye(3), np.zeros(3), K_SMALL, model)
    np.testing.assert_allclose(forward, grid[has_source], atol=1e-3, rtol=0)


def test_turning_lens_points_beyond_the_valid_radius_to_the_border() -> None:
    model = strong_lenses()[1]
    r_valid = model.valid_radius()
    corner_rd = float(np.hypot(*HD.normalized_from_pixels([0.0, 0.0])))
    assert r_valid < 1.0 and r_valid * float(model.radial_function(r_valid)) < corner_rd  # type: ignore[attr-defined]
    t = build_maps(HD, model, HD_SIZE, alpha=1.0)
    r = ray_radii(t.camera_matrix)
    beyond = r > r_valid * (1 + 1e-9)
    assert beyond.any()
    assert (t.map1[beyond] == OUTSIDE).all() and (xy(t)[1][beyond] == OUTSIDE).all()
    assert not t.valid[beyond].any()
    d = build_maps(HD, model, HD_SIZE, new_camera=t.camera_matrix, direction="distort")
    assert not d.valid[0, 0] and d.map1[0, 0] == OUTSIDE  # the raw corner has no pre-image
    image = np.full((HD_SIZE[1], HD_SIZE[0]), 200, np.uint8)
    out = cv2.remap(image, t.map1, t.map2, cv2.INTER_LANCZOS4, borderValue=0)
    assert (out[beyond] == 0).all()


def test_opencv_alpha_zero_is_not_all_valid_where_ours_is() -> None:
    # Documents why the matrix comes from our own valid region: OpenCV's
    # rectangle, traced with an unconverged inverse, reaches pixels that have
    # no source in the image.
    model = strong_lenses()[0]
    P_ref, _ = cv2.getOptimalNewCameraMatrix(HD.K, opencv_coefficients(model), HD_SIZE, 0.0)
    P, _ = optimal_new_camera(HD, model, HD_SIZE, 0.0)
    assert not build_maps(HD, model, HD_SIZE, new_camera=P_ref).valid.all()
    assert build_maps(HD, model, HD_SIZE, new_camera=P).valid.all()


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"size": (0, 480)}, InvalidInputError, "width"),
        ({"size": (640.5, 480)}, InvalidInputError, "width"),
        ({"size": (640, 480, 3)}, InvalidInputError, "size"),
        ({"alpha": 1.5}, InvalidParameterError, "alpha"),
        ({"alpha": "x"}, InvalidParameterError, "alpha"),
        ({"alpha": 0.0, "size": (1, 480)}, InvalidParameterError, "2x2"),
        ({"alpha": 0.5, "new_camera": np.eye(3)}, InvalidParameterError, "either"),
        ({"new_camera": np.eye(2)}, ShapeError, "new_camera"),
        ({"new_camera": np.zeros((3, 3))}, InvalidParameterError, "new_camera"),
        ({"R": np.zeros((3, 3))}, InvalidParameterError, "R"),
        ({"direction": "sideways"}, InvalidParameterError, "sideways"),
        ({"map_type": "float64"}, InvalidParameterError, "float64"),
    ],
)
def test_rejects_bad_arguments(kwargs: dict[str, Any], error: type[Exception], match: str) -> None:
    args = {"size": SIZE, **kwargs}
    size = args.pop("size")
    with pytest.raises(error, match=match):
        build_maps(K, mild_model("r2r4"), size, **args)


@pytest.mark.parametrize("model_id", sorted(MODELS))
@pytest.mark.parametrize("map_type", ["float32", "float32x2", "fixed16"])
@pytest.mark.parametrize("direction", ["undistort", "distort"])
def test_tables_are_written_into_caller_arrays(
    model_id: str, map_type: str, direction: str
) -> None:
    # The arrays given are the ones returned, filled bit for bit as new ones
    # would be (they start out as garbage, so every entry must be written).
    model = mild_model(model_id)
    args: dict[str, Any] = {"alpha": 0.5, "R": ROTATION, "direction": direction}
    fresh = build_maps(K, model, SIZE, map_type=map_type, **args)  # type: ignore[arg-type]
    map1 = np.full_like(fresh.map1, 7)
    map2 = None if fresh.map2 is None else np.full_like(fresh.map2, 7)
    valid = np.zeros_like(fresh.valid) if direction == "undistort" else ~fresh.valid
    again = build_maps(K, model, SIZE, map_type=map_type, map1=map1, map2=map2, valid=valid, **args)  # type: ignore[arg-type]
    assert again.map1 is map1 and again.map2 is map2 and again.valid is valid
    np.testing.assert_array_equal(map1, fresh.map1)
    if map2 is not None:
        np.testing.assert_array_equal(map2, fresh.map2)
    np.testing.assert_array_equal(valid, fresh.valid)
    assert again.roi == fresh.roi


@pytest.mark.parametrize("model_id", sorted(MODELS))
@pytest.mark.parametrize("map_type", ["float32", "fixed16"])
@pytest.mark.parametrize("direction", ["undistort", "distort"])
@pytest.mark.parametrize("R", [None, ROLL, ROTATION], ids=["none", "roll", "tilt"])
def test_tables_without_the_mask_are_the_same_tables(
    model_id: str, map_type: str, direction: str, R: np.ndarray | None
) -> None:
    # valid=False skips the mask (its own kernel variant for the fused
    # undistort tables); the tables, matrix and ROI are those built with it.
    model = mild_model(model_id)
    args: dict[str, Any] = {"alpha": 0.5, "R": R, "direction": direction, "map_type": map_type}
    full = build_maps(K, model, SIZE, **args)
    bare = build_maps(K, model, SIZE, valid=False, **args)
    assert bare.valid is None and full.valid is not None
    np.testing.assert_array_equal(bare.map1, full.map1)
    np.testing.assert_array_equal(bare.map2, full.map2)
    np.testing.assert_array_equal(bare.camera_matrix, full.camera_matrix)
    assert bare.roi == full.roi


def test_rejects_bad_output_arrays() -> None:
    h, w = SIZE[1], SIZE[0]
    f32 = np.zeros((h, w), np.float32)
    cases: list[tuple[dict[str, Any], str]] = [
        ({"map1": np.zeros((h, w + 1), np.float32), "map2": f32}, r"map1 .*shape \(480, 640\)"),
        ({"map1": np.zeros((h, w), np.float64), "map2": f32}, "map1 .*float32.*got float64"),
        ({"map1": f32, "map2": np.zeros((h, w), np.int16)}, "map2 .*float32.*got int16"),
        ({"map1": np.zeros((h, 2 * w), np.float32)[:, ::2], "map2": f32}, "non-contiguous"),
        ({"map1": f32, "map2": f32}, "map2 overlaps"),
        ({"map1": [[0.0]]}, "map1 must be .*got list"),
        (
            {"map_type": "float32x2", "map1": np.zeros((h, w, 2), np.float32), "map2": f32},
            "no map2",
        ),
        ({"map_type": "fixed16", "map1": np.zeros((h, w, 2), np.uint16)}, "map1 .*int16.*uint16"),
        ({"map_type": "fixed16", "map2": np.zeros((h, w, 2), np.uint16)}, "map2 .*shape"),
        ({"valid": np.zeros((h, w), np.uint8)}, "valid .*bool.*uint8"),
    ]
    read_only = np.zeros((h, w), np.float32)
    read_only.flags.writeable = False
    cases.append(({"map1": read_only}, "read-only"))
    for kwargs, match in cases:
        with pytest.raises(ShapeError, match=match):
            build_maps(K, mild_model("r2r4"), SIZE, **kwargs)


def test_tables_are_frozen() -> None:
    t = build_maps(K, mild_model("r1r2"), (32, 24))
    assert isinstance(t, RemapTables)
    with pytest.raises(AttributeError):
        t.roi = (0, 0, 1, 1)  # type: ignore[misc]


def test_the_valid_region_is_kept_per_camera_and_model() -> None:
    # The region is cached by camera, model class, parameters, options and size:
    # a lens that differs in any of them gets its own.
    a = build_maps(K, mild_model("r2r4"), SIZE, alpha=0.0).camera_matrix
    again = build_maps(K, mild_model("r2r4"), SIZE, alpha=0.0).camera_matrix
    np.testing.assert_array_equal(a, again)
    stronger = build_maps(K, make_model("r2r4", {"k1": -0.3, "k2": 0.05}), SIZE, alpha=0.0)
    assert stronger.camera_matrix[0, 0] < a[0, 0]
    other_r2 = make_model("piecewise", MILD["piecewise"][0], r2=0.7)
    assert not np.array_equal(
        build_maps(K, other_r2, SIZE, alpha=0.0).camera_matrix,
        build_maps(K, mild_model("piecewise"), SIZE, alpha=0.0).camera_matrix,
    )
    shifted = Intrinsics(K.alpha, K.gamma, K.beta, K.u0 + 5.0, K.v0)
    assert build_maps(shifted, mild_model("r2r4"), SIZE, alpha=0.0).camera_matrix[0, 2] != a[0, 2]


def check_random_lens(model: LensModel, alpha: float) -> None:
    """alpha = 0 all valid; the ROI all valid; entries = forward model; alpha = 1 keeps all."""
    assert build_maps(K_SMALL, model, SIZE_SMALL, alpha=0.0).valid.all()
    t = build_maps(K_SMALL, model, SIZE_SMALL, alpha=alpha)
    x, y, w, h = t.roi
    assert t.valid[y : y + h, x : x + w].all()
    grid = np.stack(every_pixel(SIZE_SMALL), axis=-1)
    rays = np.concatenate([grid, np.ones((*grid.shape[:-1], 1))], axis=-1)
    rays = rays @ np.linalg.inv(t.camera_matrix).T
    forward = K_SMALL.pixels_from_normalized(model.distort(rays[..., :2] / rays[..., 2:]))
    table = np.stack(xy(t), axis=-1)
    np.testing.assert_allclose(table[t.valid], forward[t.valid], atol=1e-3, rtol=0)
    one = build_maps(K_SMALL, model, SIZE_SMALL, alpha=1.0, direction="distort")
    inside, band = has_pre_image(model, K_SMALL, grid)
    np.testing.assert_array_equal(one.valid[~band], inside[~band])


def has_pre_image(
    model: LensModel, camera: Intrinsics, pixels: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Which raw pixels ``(..., 2)`` have a pre-image within the valid radius (a radial model).

    Decided by the forward model alone, r_d <= r_valid f(r_valid) (independent
    of any inverse), with the 1e-9 band around that radius where rounding may
    go either way.
    """
    assert isinstance(model, RadialModel)
    r_valid = model.valid_radius()
    rd_valid = r_valid * float(model.radial_function(r_valid))
    xy_d = camera.normalized_from_pixels(pixels)
    rd = np.hypot(xy_d[..., 0], xy_d[..., 1])
    return rd <= rd_valid, np.abs(rd - rd_valid) < 1e-9 * rd_valid


@settings(max_examples=40, deadline=None)
@given(
    f1=st.floats(0.8, 1.15),
    d1=st.floats(-0.6, 0.3),
    f2=st.floats(0.5, 1.3),
    r2=st.floats(0.3, 1.2),
    alpha=st.floats(0.0, 1.0),
)
def test_random_piecewise_lenses(f1: float, d1: float, f2: float, r2: float, alpha: float) -> None:
    # About a third of these turn over inside the image (valid radius < corner).
    model = make_model("piecewise", {"f1": f1, "d1": d1, "f2": f2}, r2=r2)
    assume(model.valid_radius() >= 0.25)
    check_random_lens(model, alpha)


@settings(max_examples=15, deadline=None)
@given(k1=st.floats(-0.6, 0.4), k2=st.floats(-0.3, 0.4), alpha=st.floats(0.0, 1.0))
def test_random_r2r4_lenses(k1: float, k2: float, alpha: float) -> None:
    model = make_model("r2r4", {"k1": k1, "k2": k2})
    assume(model.valid_radius() >= 0.3)
    check_random_lens(model, alpha)
