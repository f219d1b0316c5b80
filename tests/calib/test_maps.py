"""Tests of calib.maps: remap tables against OpenCV, round trips, validity.

References come from OpenCV in the same run (cv2.initUndistortRectifyMap,
cv2.getOptimalNewCameraMatrix, cv2.convertMaps). Tolerances: 1e-3 px is the
specification; float32 storage itself rounds a coordinate near 2000 px by
6e-5 px.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import calib.maps.remap as maps_module
from calib import Intrinsics, make_model, project_points, undistort_points
from calib.errors import InvalidInputError, InvalidParameterError, ShapeError
from calib.maps import (
    INTERPOLATIONS,
    OUTSIDE,
    RemapTables,
    build_maps,
    distort_image,
    optimal_new_camera,
    remap_image,
    undistort_image,
)
from calib.maps.remap import REMAP_BAND_PIXELS
from calib.maps.tables import _radial_table
from calib.models import MODELS, LensModel
from calib.models.base import RadialModel
from calib.models.piecewise import MAX_SEGMENTS

SIZE = (640, 480)
K = Intrinsics(520.0, 0.0, 515.0, 322.3, 236.8)
#: A 1920x1080 camera with fx = 1000, as in model.md section 3.
K_HD = Intrinsics(1000.0, 0.0, 1000.0, 959.5, 539.5)
SIZE_HD = (1920, 1080)
#: A small camera for the tests that walk many lenses.
K_SMALL = Intrinsics(130.0, 0.0, 128.0, 80.3, 59.6)
SIZE_SMALL = (160, 120)

#: One mild example lens per registered model (about 10 % barrel at the corner).
EXAMPLES: dict[str, tuple[dict[str, float], dict[str, Any]]] = {
    "r2r4": ({"k1": -0.2, "k2": 0.05}, {}),
    "r1r2": ({"k1": -0.05, "k2": -0.1}, {}),
    "piecewise": ({"f1": 0.97, "d1": -0.09, "f2": 0.89}, {"r2": 0.8}),
    "opencv5": ({"k1": -0.2, "k2": 0.05, "p1": 1e-3, "p2": -6e-4, "k3": 0.01}, {}),
}


def example(model_id: str) -> LensModel:
    params, options = EXAMPLES[model_id]
    return make_model(model_id, params, **options)


def opencv_coefficients(model: LensModel) -> np.ndarray:
    dist = model.opencv_coefficients()
    assert dist is not None
    return dist


def xy(tables: RemapTables) -> tuple[np.ndarray, np.ndarray]:
    """The x and y tables of a ``"float32"`` table pair."""
    assert tables.map2 is not None
    return tables.map1, tables.map2


def bilinear(image: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear interpolation in float64 (cv2.remap quantises its weights)."""
    x0 = np.clip(np.floor(x).astype(int), 0, image.shape[1] - 2)
    y0 = np.clip(np.floor(y).astype(int), 0, image.shape[0] - 2)
    fx, fy = x - x0, y - y0
    img = image.astype(np.float64)
    top = img[y0, x0] * (1 - fx) + img[y0, x0 + 1] * fx
    bottom = img[y0 + 1, x0] * (1 - fx) + img[y0 + 1, x0 + 1] * fx
    return top * (1 - fy) + bottom * fy


def test_every_registered_model_has_an_example() -> None:
    assert set(EXAMPLES) == set(MODELS)


# -- against OpenCV --------------------------------------------------------------

#: The models OpenCV can express, from the registry (r2r4 and opencv5 today).
OPENCV_MODELS = sorted(m for m, cls in MODELS.items() if cls.opencv_expressible)
ROTATION = cv2.Rodrigues(np.array([0.02, -0.03, 0.01]))[0]
#: A rotation about the optical axis only: rows of the output stay at one depth
#: but not at one height (the kernels' affine-row case; ROTATION tilts them).
ROLL = cv2.Rodrigues(np.array([0.0, 0.0, 0.05]))[0]


@pytest.mark.parametrize("model_id", OPENCV_MODELS)
@pytest.mark.parametrize("alpha", [0.0, 0.35, 1.0])
@pytest.mark.parametrize("rotate", [False, True])
def test_matches_opencv_init_undistort_rectify_map(
    model_id: str, alpha: float, rotate: bool
) -> None:
    model = example(model_id)
    dist = opencv_coefficients(model)
    P, _ = cv2.getOptimalNewCameraMatrix(K.K, dist, SIZE, alpha)
    R = ROTATION if rotate else None
    ref_x, ref_y = cv2.initUndistortRectifyMap(K.K, dist, R, P, SIZE, cv2.CV_32FC1)
    tables = build_maps(K, model, SIZE, new_camera=P, R=R)
    v = tables.valid
    assert v.mean() > 0.8
    np.testing.assert_allclose(tables.map1[v], ref_x[v], atol=1e-3, rtol=0)
    np.testing.assert_allclose(xy(tables)[1][v], ref_y[v], atol=1e-3, rtol=0)
    # Where we say invalid, OpenCV's source is outside the image too (this
    # lens is mild: nothing is beyond its valid radius).
    outside = (
        (ref_x < -1e-3)
        | (ref_x > SIZE[0] - 1 + 1e-3)
        | (ref_y < -1e-3)
        | (ref_y > SIZE[1] - 1 + 1e-3)
    )
    np.testing.assert_array_equal(~v, outside)


class Kinked(RadialModel):
    """A test lens whose f is continuous but has a kink at r = 0.3 (not C^1).

    ``f = 1 - k r^2`` up to the knot, then a straight line whose slope is 0.05
    above the first segment's there. The undistort kernel evaluates C^1
    piecewise lenses in truncated powers; this one must take the selects.
    """

    id = "test-kinked"
    closed_form_inverse = False
    knot = 0.3

    @classmethod
    def param_names_for(cls, **options: Any) -> tuple[str, ...]:
        return ("k",)

    @classmethod
    def initial_params(cls, **options: Any) -> dict[str, float]:
        return {"k": 0.0}

    def coefficient_table(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        r_k, kink = self.knot, 0.05
        # Segment 2: f(r_k) + (f'(r_k) + kink) (r - r_k), with f(r_k) = 1 - k r_k^2, f' = -2 k r_k.
        base = np.array([[1.0, 0.0, 0.0], [1.0 - kink * r_k, kink, 0.0]])
        jac = np.zeros((2, 3, 1))
        jac[0, 2, 0] = -1.0
        jac[1, 0, 0] = -r_k * r_k + 2 * r_k * r_k
        jac[1, 1, 0] = -2 * r_k
        return np.array([r_k]), base, jac


#: Lenses besides the registry's examples whose tables take other kernel paths:
#: four segments (three knots in truncated powers) and a kinked lens (selects).
EXTRA_LENSES: dict[str, Any] = {
    "piecewise-4": lambda: make_model(
        "piecewise",
        {"f1": 0.99, "d1": -0.04, "f2": 0.96, "f3": 0.92, "f4": 0.87},
        r2=0.8,
        segments=4,
    ),
    "kinked": lambda: Kinked({"k": 0.2}),
}


def lens(name: str) -> LensModel:
    return EXTRA_LENSES[name]() if name in EXTRA_LENSES else example(name)


def test_the_kinked_test_lens_is_continuous_with_a_kink() -> None:
    model = lens("kinked")
    r = Kinked.knot + np.array([-1e-9, 1e-9])
    f = model.distort(np.stack([r, np.zeros(2)], axis=-1))[:, 0] / r
    assert abs(f[1] - f[0]) < 1e-9
    assert abs(1 - 0.2 * Kinked.knot**2 - f[0]) < 1e-9
    slope = (model.coefficients[1, 1], -2 * 0.2 * Kinked.knot)
    assert abs(slope[0] - slope[1] - 0.05) < 1e-12


@pytest.mark.parametrize("segments", range(2, MAX_SEGMENTS + 1))
def test_piecewise_lenses_are_evaluated_in_truncated_powers(segments: int) -> None:
    # The kernel's truncated-power form of f against the model's own f
    # (model.distort / r in float64, through the per-segment coefficients), to
    # the coefficients' rounding (1e-13 of f is 1e-10 px at fx = 1000).
    rng = np.random.default_rng(segments)
    values = 1.0 - np.cumsum(rng.uniform(0.0, 0.04, segments))
    params = {"f1": values[0], "d1": -0.05, **{f"f{i + 1}": v for i, v in enumerate(values)}}
    model = make_model("piecewise", params, r2=0.9, segments=segments)
    table = _radial_table(model)  # type: ignore[arg-type]
    assert table.jumps is not None and table.jumps.shape == (segments - 1, 1)
    r = np.linspace(1e-3, 1.6, 4001)
    c = table.coeffs[0]
    spline = c[0] + r * (c[1] + r * c[2])
    for t_k, (jump,) in zip(table.knots[:-1], table.jumps, strict=True):
        spline += jump * np.maximum(r - t_k, 0.0) ** 2
    f = model.distort(np.stack([r, np.zeros_like(r)], axis=-1))[:, 0] / r
    np.testing.assert_allclose(spline, f, rtol=0, atol=1e-13)


def test_lenses_without_a_c1_join_take_the_selects() -> None:
    assert _radial_table(lens("kinked")).jumps is None  # type: ignore[arg-type]
    assert _radial_table(example("r1r2")).jumps is None  # type: ignore[arg-type]


@pytest.mark.parametrize("model_id", [*sorted(MODELS), *EXTRA_LENSES])
@pytest.mark.parametrize("rotate", ["none", "roll", "tilt"])
def test_tables_are_the_forward_model_to_float32_rounding(model_id: str, rotate: str) -> None:
    # Reference: each output pixel's ray through numpy in float64, distorted
    # by the model's own (numpy) distort and projected with A, then compared
    # with the float32 table: at most half a float32 step from it (correct
    # rounding), plus 1e-9 px for the float64 evaluations' own rounding. The
    # three rotations are the kernels' three row cases (calib.maps.kernels:
    # upright, affine, projective); the extra lenses the kernels' two ways of
    # evaluating a piecewise f (truncated powers, selects).
    model = lens(model_id)
    R = {"none": None, "roll": ROLL, "tilt": ROTATION}[rotate]
    t = build_maps(K, model, SIZE, alpha=0.3, R=R)
    assert_forward_model(t, model, R, t.valid)


def assert_forward_model(
    t: RemapTables, model: LensModel, R: np.ndarray | None, where: np.ndarray
) -> None:
    """The float32 tables within half a float32 step (+1e-9 px) of the forward model at ``where``."""
    qx, qy = pixel_grid(t.map1.shape[1::-1])
    q = np.stack([qx, qy, np.ones_like(qx)], axis=-1).reshape(-1, 3).astype(np.float64)
    R_m = np.eye(3) if R is None else R
    rays = q @ np.linalg.inv(t.camera_matrix @ R_m).T
    ref = K.pixels_from_normalized(model.distort(rays[:, :2] / rays[:, 2:])).reshape(*qx.shape, 2)
    for table, exact in zip(xy(t), (ref[..., 0], ref[..., 1]), strict=True):
        half_step = 0.5 * np.spacing(np.abs(exact[where]).astype(np.float32)).astype(np.float64)
        assert (np.abs(table[where] - exact[where]) <= half_step + 1e-9).all()


@pytest.mark.parametrize("model_id", ["piecewise", "piecewise-4"])
@pytest.mark.parametrize("centre", [(-150.0, 240.0), (900.0, 700.0), (320.0, -400.0)])
def test_split_rows_with_the_centre_outside_the_image(
    model_id: str, centre: tuple[float, float]
) -> None:
    # An output camera whose principal point lies off the image: along each
    # row r^2 has its vertex left or right of the image (or every row is far
    # from the axis), so the runs of one segment start or end at the border
    # or are empty. Every computed source (not only those inside the image)
    # against the forward model.
    model = lens(model_id)
    P = np.array([[900.0, 0.0, centre[0]], [0.0, 900.0, centre[1]], [0.0, 0.0, 1.0]])
    t = build_maps(K, model, SIZE, new_camera=P)
    computed = xy(t)[0] != OUTSIDE
    assert computed.mean() > 0.3
    assert_forward_model(t, model, None, computed)


@pytest.mark.parametrize("model_id", OPENCV_MODELS)
@pytest.mark.parametrize("alpha", [0.0, 0.5, 1.0])
def test_alpha_agrees_with_opencv_on_a_mild_lens(model_id: str, alpha: float) -> None:
    # OpenCV traces the boundary with 5 fixed-point iterations of the inverse,
    # which on this mild lens leave its alpha = 1 rectangle about 0.12 px too
    # large at the image edges (see the tightness test below); so the two
    # matrices place every image point within 0.2 px of each other.
    model = example(model_id)
    dist = opencv_coefficients(model)
    P_ref, roi_ref = cv2.getOptimalNewCameraMatrix(K.K, dist, SIZE, alpha)
    P, roi = optimal_new_camera(K, model, SIZE, alpha)
    corners = np.array(
        [[0, 0, 1], [SIZE[0] - 1, 0, 1], [0, SIZE[1] - 1, 1], [SIZE[0] - 1, SIZE[1] - 1, 1.0]]
    )
    moved = corners @ (P @ np.linalg.inv(P_ref)).T
    assert np.abs(moved[:, :2] / moved[:, 2:] - corners[:, :2]).max() < 0.2
    tables = build_maps(K, model, SIZE, alpha=alpha)
    np.testing.assert_array_equal(tables.camera_matrix, P)
    assert tables.roi == roi
    # OpenCV's ROI is the rounded rectangle, its width a distance between pixel
    # centres; ours counts whole pixels that are all valid.
    for ours, ref in zip(roi, roi_ref, strict=True):
        assert abs(ours - ref) <= 1


@pytest.mark.parametrize("model_id", sorted(MODELS))
def test_alpha_is_tight(model_id: str) -> None:
    # alpha = 0: every output pixel valid, and the table reaches the image edges;
    # alpha = 1: every raw pixel lands in the ideal image, which it fills.
    model = example(model_id)
    zero = build_maps(K, model, SIZE, alpha=0.0)
    assert zero.valid.all()
    assert zero.roi == (0, 0, *SIZE)
    for m, hi in zip(xy(zero), (SIZE[0] - 1, SIZE[1] - 1), strict=True):
        assert abs(m.min()) < 1e-3 or abs(m.max() - hi) < 1e-3
    one = build_maps(K, model, SIZE, alpha=1.0, direction="distort")
    assert one.valid.all()
    for m, hi in zip(xy(one), (SIZE[0] - 1, SIZE[1] - 1), strict=True):
        assert abs(m.min()) < 1e-3 and abs(m.max() - hi) < 1e-3


# -- inverse pairs, every model ------------------------------------------------------


def pixel_grid(size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    return np.meshgrid(np.arange(size[0], dtype=float), np.arange(size[1], dtype=float))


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
    model = example(model_id)
    und = build_maps(camera, model, SIZE, alpha=alpha, R=ROTATION)
    P = und.camera_matrix
    qx, qy = pixel_grid(SIZE)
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
    model = example(model_id)
    und = build_maps(K, model, SIZE, alpha=alpha)
    dis = build_maps(K, model, SIZE, new_camera=und.camera_matrix, direction="distort")
    qx, qy = pixel_grid(SIZE)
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
    model = example(model_id)
    R = ROTATION if rotate else None
    for alpha in (0.0, 0.5, 1.0):
        t = build_maps(K, model, SIZE, alpha=alpha, R=R, direction=direction)  # type: ignore[arg-type]
        x, y, w, h = t.roi
        assert w > 0.8 * SIZE[0] and h > 0.8 * SIZE[1]
        assert t.valid[y : y + h, x : x + w].all()
    if direction == "undistort":
        # alpha = 0 with a rotation still makes every output pixel valid.
        assert build_maps(K, model, SIZE, alpha=0.0, R=R).valid.all()


# -- map types -------------------------------------------------------------------------


def test_map_types_have_opencv_layouts() -> None:
    model = example("piecewise")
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
    model = example("r2r4")
    f = build_maps(K, model, SIZE, alpha=0.4)
    fx = build_maps(K, model, SIZE, alpha=0.4, map_type="fixed16")
    a = cv2.remap(image, f.map1, f.map2, cv2.INTER_LINEAR)
    b = cv2.remap(image, fx.map1, fx.map2, cv2.INTER_LINEAR)
    bound = (60 / 17 + 60 / 23) / 64
    assert np.abs(a - b)[f.valid].max() <= bound + 1e-3
    assert np.abs(a - b)[f.valid].mean() < bound / 4


# -- strong distortion: never fold back ------------------------------------------------

#: r2r4 k = (-0.45, 0.25) on K_HD: r f(r) keeps increasing, but OpenCV's five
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
    qx, qy = pixel_grid(SIZE_HD)
    xy = np.linalg.solve(P[:2, :2], np.stack([qx - P[0, 2], qy - P[1, 2]]).reshape(2, -1)).T
    return np.hypot(xy[:, 0], xy[:, 1]).reshape(qx.shape)


@pytest.mark.parametrize("model", strong_lenses(), ids=lambda m: m.id)
@pytest.mark.parametrize("alpha", [0.0, 0.5, 1.0])
def test_strong_distortion_never_folds_corners(model: LensModel, alpha: float) -> None:
    t = build_maps(K_HD, model, SIZE_HD, alpha=alpha)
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
        d = build_maps(K_HD, model, SIZE_HD, new_camera=t.camera_matrix, direction="distort")
        _, ok = model.undistort(K_HD.normalized_from_pixels(np.stack(pixel_grid(SIZE_HD), axis=-1)))
        np.testing.assert_array_equal(d.valid, ok)


@pytest.mark.parametrize(
    "model", [*(example(m) for m in sorted(MODELS)), *strong_lenses()], ids=lambda m: m.id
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
    grid = np.stack(pixel_grid(SIZE_SMALL), axis=-1)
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
    corner_rd = float(np.hypot(*K_HD.normalized_from_pixels([0.0, 0.0])))
    assert r_valid < 1.0 and r_valid * float(model.radial_function(r_valid)) < corner_rd  # type: ignore[attr-defined]
    t = build_maps(K_HD, model, SIZE_HD, alpha=1.0)
    r = ray_radii(t.camera_matrix)
    beyond = r > r_valid * (1 + 1e-9)
    assert beyond.any()
    assert (t.map1[beyond] == OUTSIDE).all() and (xy(t)[1][beyond] == OUTSIDE).all()
    assert not t.valid[beyond].any()
    d = build_maps(K_HD, model, SIZE_HD, new_camera=t.camera_matrix, direction="distort")
    assert not d.valid[0, 0] and d.map1[0, 0] == OUTSIDE  # the raw corner has no pre-image
    image = np.full((SIZE_HD[1], SIZE_HD[0]), 200, np.uint8)
    out = cv2.remap(image, t.map1, t.map2, cv2.INTER_LANCZOS4, borderValue=0)
    assert (out[beyond] == 0).all()


def test_opencv_alpha_zero_is_not_all_valid_where_ours_is() -> None:
    # Documents why the matrix comes from our own valid region: OpenCV's
    # rectangle, traced with an unconverged inverse, reaches pixels that have
    # no source in the image.
    model = strong_lenses()[0]
    P_ref, _ = cv2.getOptimalNewCameraMatrix(K_HD.K, opencv_coefficients(model), SIZE_HD, 0.0)
    P, _ = optimal_new_camera(K_HD, model, SIZE_HD, 0.0)
    assert not build_maps(K_HD, model, SIZE_HD, new_camera=P_ref).valid.all()
    assert build_maps(K_HD, model, SIZE_HD, new_camera=P).valid.all()


# -- images ------------------------------------------------------------------------------


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32])
@pytest.mark.parametrize("channels", [None, 1, 3, 4, 5])
def test_undistort_image_any_channels_and_depth(dtype: type, channels: int | None) -> None:
    rng = np.random.default_rng(0)
    shape = (SIZE[1], SIZE[0]) if channels is None else (SIZE[1], SIZE[0], channels)
    image: np.ndarray = (rng.random(shape) * 200).astype(dtype)
    model = example("piecewise")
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
    tables = build_maps(k, example("piecewise"), size, map_type=map_type, valid=False)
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
    model = example("opencv5")
    out = distort_image(image, K, model, alpha=0.2, interpolation=interpolation)
    t = build_maps(K, model, SIZE, alpha=0.2, direction="distort")
    for c in (0, 6):
        ref = cv2.remap(np.ascontiguousarray(image[..., c]), t.map1, t.map2, interpolation)
        np.testing.assert_array_equal(out[..., c], ref)


def test_distort_image_renders_a_straight_line_curved_and_back() -> None:
    model = example("r2r4")
    ideal = np.zeros((SIZE[1], SIZE[0]), np.float32)
    ideal[60, :] = 1.0  # a straight horizontal line near the top
    raw = distort_image(ideal, K, model, new_camera=K.K, interpolation=cv2.INTER_LINEAR)
    rows = np.argmax(raw, axis=0)
    assert rows.max() - rows.min() > 5  # barrel distortion bends it
    back = undistort_image(raw, K, model, new_camera=K.K)
    assert abs(int(np.argmax(back[:, SIZE[0] // 2])) - 60) <= 1


def test_border_mode_and_value_are_used() -> None:
    image = np.full((SIZE[1], SIZE[0]), 50, np.uint8)
    model = example("r2r4")
    t = build_maps(K, model, SIZE, alpha=1.0)
    # Sources more than a pixel outside: no image pixel takes part.
    far = (t.map1 < -1) | (t.map1 > SIZE[0]) | (xy(t)[1] < -1) | (xy(t)[1] > SIZE[1])
    assert far.sum() > 1000
    out = undistort_image(image, K, model, alpha=1.0, border_value=7)
    assert (out[far] == 7).all()
    out = undistort_image(image, K, model, alpha=1.0, border_mode=cv2.BORDER_REPLICATE)
    assert (out == 50).all()


# -- validation -----------------------------------------------------------------------------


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
        build_maps(K, example("r2r4"), size, **args)


# -- caller-supplied output arrays ----------------------------------------------------------


@pytest.mark.parametrize("model_id", sorted(MODELS))
@pytest.mark.parametrize("map_type", ["float32", "float32x2", "fixed16"])
@pytest.mark.parametrize("direction", ["undistort", "distort"])
def test_tables_are_written_into_caller_arrays(
    model_id: str, map_type: str, direction: str
) -> None:
    # The arrays given are the ones returned, filled bit for bit as new ones
    # would be (they start out as garbage, so every entry must be written).
    model = example(model_id)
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
    model = example(model_id)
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
            build_maps(K, example("r2r4"), SIZE, **kwargs)


def test_rejects_bad_images() -> None:
    model = example("r2r4")
    with pytest.raises(ShapeError, match="float64"):
        undistort_image(np.zeros((4, 4)), K, model)
    with pytest.raises(ShapeError, match="shape"):
        undistort_image(np.zeros(4, np.uint8), K, model)


def test_tables_are_frozen() -> None:
    t = build_maps(K, example("r1r2"), (32, 24))
    assert isinstance(t, RemapTables)
    with pytest.raises(AttributeError):
        t.roi = (0, 0, 1, 1)  # type: ignore[misc]


def test_the_valid_region_is_kept_per_camera_and_model() -> None:
    # The region is cached by camera, model class, parameters, options and size:
    # a lens that differs in any of them gets its own.
    a = build_maps(K, example("r2r4"), SIZE, alpha=0.0).camera_matrix
    again = build_maps(K, example("r2r4"), SIZE, alpha=0.0).camera_matrix
    np.testing.assert_array_equal(a, again)
    stronger = build_maps(K, make_model("r2r4", {"k1": -0.3, "k2": 0.05}), SIZE, alpha=0.0)
    assert stronger.camera_matrix[0, 0] < a[0, 0]
    other_r2 = make_model("piecewise", EXAMPLES["piecewise"][0], r2=0.7)
    assert not np.array_equal(
        build_maps(K, other_r2, SIZE, alpha=0.0).camera_matrix,
        build_maps(K, example("piecewise"), SIZE, alpha=0.0).camera_matrix,
    )
    shifted = Intrinsics(K.alpha, K.gamma, K.beta, K.u0 + 5.0, K.v0)
    assert build_maps(shifted, example("r2r4"), SIZE, alpha=0.0).camera_matrix[0, 2] != a[0, 2]


# -- random lenses ------------------------------------------------------------------------


def check_random_lens(model: LensModel, alpha: float) -> None:
    """alpha = 0 all valid; the ROI all valid; entries = forward model; alpha = 1 keeps all."""
    assert build_maps(K_SMALL, model, SIZE_SMALL, alpha=0.0).valid.all()
    t = build_maps(K_SMALL, model, SIZE_SMALL, alpha=alpha)
    x, y, w, h = t.roi
    assert t.valid[y : y + h, x : x + w].all()
    grid = np.stack(pixel_grid(SIZE_SMALL), axis=-1)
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
