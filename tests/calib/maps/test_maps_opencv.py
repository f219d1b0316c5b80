"""Remap tables against OpenCV's (cv2.initUndistortRectifyMap, getOptimalNewCameraMatrix) and the forward model, per kernel path.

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

from calib import make_model
from calib.maps import OUTSIDE, RemapTables, build_maps, optimal_new_camera
from calib.maps.tables import radial_table
from calib.models import MODELS, LensModel
from calib.models.base import RadialModel
from calib.models.piecewise import MAX_SEGMENTS
from tests.support.lenses import MILD, mild_model
from tests.support.maps import ROLL, ROTATION, SIZE, K, every_pixel, opencv_coefficients, xy


def test_every_registered_model_has_an_mild_model() -> None:
    assert set(MILD) == set(MODELS)


#: The models OpenCV can express, from the registry (r2r4 and opencv5 today).
OPENCV_MODELS = sorted(m for m, cls in MODELS.items() if cls.opencv_expressible)


@pytest.mark.parametrize("model_id", OPENCV_MODELS)
@pytest.mark.parametrize("alpha", [0.0, 0.35, 1.0])
@pytest.mark.parametrize("rotate", [False, True])
def test_matches_opencv_init_undistort_rectify_map(
    model_id: str, alpha: float, rotate: bool
) -> None:
    model = mild_model(model_id)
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
    return EXTRA_LENSES[name]() if name in EXTRA_LENSES else mild_model(name)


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
    table = radial_table(model)  # type: ignore[arg-type]
    assert table.jumps is not None and table.jumps.shape == (segments - 1, 1)
    r = np.linspace(1e-3, 1.6, 4001)
    c = table.coeffs[0]
    spline = c[0] + r * (c[1] + r * c[2])
    for t_k, (jump,) in zip(table.knots[:-1], table.jumps, strict=True):
        spline += jump * np.maximum(r - t_k, 0.0) ** 2
    f = model.distort(np.stack([r, np.zeros_like(r)], axis=-1))[:, 0] / r
    np.testing.assert_allclose(spline, f, rtol=0, atol=1e-13)


def test_lenses_without_a_c1_join_take_the_selects() -> None:
    assert radial_table(lens("kinked")).jumps is None  # type: ignore[arg-type]
    assert radial_table(mild_model("r1r2")).jumps is None  # type: ignore[arg-type]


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
    qx, qy = every_pixel(t.map1.shape[1::-1])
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
    model = mild_model(model_id)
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
    model = mild_model(model_id)
    zero = build_maps(K, model, SIZE, alpha=0.0)
    assert zero.valid.all()
    assert zero.roi == (0, 0, *SIZE)
    for m, hi in zip(xy(zero), (SIZE[0] - 1, SIZE[1] - 1), strict=True):
        assert abs(m.min()) < 1e-3 or abs(m.max() - hi) < 1e-3
    one = build_maps(K, model, SIZE, alpha=1.0, direction="distort")
    assert one.valid.all()
    for m, hi in zip(xy(one), (SIZE[0] - 1, SIZE[1] - 1), strict=True):
        assert abs(m.min()) < 1e-3 and abs(m.max() - hi) < 1e-3
