"""Remap tables of the angular (wide-angle) models against OpenCV's fisheye functions.

References: cv2.fisheye.initUndistortRectifyMap and cv2.fisheye.undistortImage
(the Kannala-Brandt model, OpenCV's own tables in the same run); for
piecewise-theta, the same OpenCV tables of the Kannala-Brandt lens it is fitted
to (a linear least-squares fit of h(theta), done here), within the fit's own
deviation; and the forward model (round trips of distort and undistort tables).
Tolerances: 1e-3 px is the tables' specification (docs/maps.md); float32 storage
rounds a coordinate near 640 px by 3e-5 px.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from calib import Intrinsics
from calib.maps import build_maps, undistort_image
from calib.maps.region import LARGEST_FIELD_DEG, R_LARGEST, ValidRegion
from calib.models import AngularModel, make_model
from tests.support.lenses import fitted_piecewise_theta
from tests.support.maps import ROTATION, SIZE, K

#: A 2.8 mm-like lens on the 640x480 camera: OpenCV fisheye coefficients.
KB = {"k1": -0.02, "k2": 0.003, "k3": -0.0005, "k4": 0.00002}
#: A camera whose raw image reaches beyond 90 degrees (about 120 degrees at the corners).
K_WIDE = Intrinsics(200.0, 0.0, 200.0, 319.5, 239.5)
P_NEW = np.array([[560.0, 0.0, 330.0], [0.0, 550.0, 230.0], [0.0, 0.0, 1.0]])


def _kb() -> AngularModel:
    model = make_model("kannala-brandt", KB)
    assert isinstance(model, AngularModel)
    return model


def _fitted_piecewise_theta(kb: AngularModel, theta_max: float) -> tuple[AngularModel, float]:
    fitted, deviation = fitted_piecewise_theta(kb, theta_max)
    assert isinstance(fitted, AngularModel)
    return fitted, deviation


@pytest.mark.parametrize("rotate", [False, True])
@pytest.mark.parametrize("map_type", ["float32", "fixed16"])
def test_kannala_brandt_matches_opencv_fisheye_tables(rotate: bool, map_type: str) -> None:
    kb = _kb()
    D = kb.fisheye_coefficients()
    R = ROTATION if rotate else np.eye(3)
    cv_type = cv2.CV_32FC1 if map_type == "float32" else cv2.CV_16SC2
    ref1, ref2 = cv2.fisheye.initUndistortRectifyMap(K.K, D, R, P_NEW, SIZE, cv_type)
    tables = build_maps(K, kb, SIZE, new_camera=P_NEW, R=R, map_type=map_type)
    v = tables.valid
    assert v.mean() > 0.8
    if map_type == "float32":
        assert tables.map2 is not None
        np.testing.assert_allclose(tables.map1[v], ref1[v], atol=1e-3, rtol=0)
        np.testing.assert_allclose(tables.map2[v], ref2[v], atol=1e-3, rtol=0)
    else:
        # fixed16 positions are 1/32 px: a source on a rounding boundary may
        # round either way, by one step at most.
        ours = tables.map1[v].astype(np.int32) * 32
        assert tables.map2 is not None
        frac = tables.map2[v].astype(np.int32)
        ours_x, ours_y = ours[:, 0] + (frac & 31), ours[:, 1] + (frac >> 5)
        theirs = ref1[v].astype(np.int32) * 32
        ref_frac = ref2[v].astype(np.int32)
        assert np.abs(ours_x - theirs[:, 0] - (ref_frac & 31)).max() <= 1
        assert np.abs(ours_y - theirs[:, 1] - (ref_frac >> 5)).max() <= 1


def test_kannala_brandt_undistorted_image_matches_opencv() -> None:
    kb = _kb()
    rng = np.random.default_rng(3)
    image = cv2.GaussianBlur(rng.integers(0, 256, (SIZE[1], SIZE[0]), dtype=np.uint8), (7, 7), 2)
    ref = cv2.fisheye.undistortImage(image, K.K, kb.fisheye_coefficients(), Knew=P_NEW)
    ours = undistort_image(image, K, kb, new_camera=P_NEW)
    # undistortImage samples with bilinear interpolation and a constant border;
    # the same tables give the same image up to one grey level (1/32 px weights).
    tables = build_maps(K, kb, SIZE, new_camera=P_NEW)
    inner = cv2.erode(tables.valid.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    diff = np.abs(ours.astype(int) - ref.astype(int))[inner]
    assert diff.max() <= 1


@pytest.mark.parametrize("rotate", [False, True])
def test_fitted_piecewise_theta_matches_opencv_fisheye_within_its_deviation(rotate: bool) -> None:
    kb = _kb()
    theta_max = 1.35  # beyond the 640x480 camera's corners (about 0.7 rad)
    pt, deviation = _fitted_piecewise_theta(kb, theta_max)
    assert deviation < 1e-3  # a real fit, not a different lens
    R = ROTATION if rotate else np.eye(3)
    ref_x, ref_y = cv2.fisheye.initUndistortRectifyMap(
        K.K, kb.fisheye_coefficients(), R, P_NEW, SIZE, cv2.CV_32FC1
    )
    tables = build_maps(K, pt, SIZE, new_camera=P_NEW, R=R)
    v = tables.valid
    assert v.mean() > 0.8
    tol = K.alpha * deviation + 1e-3  # the fit's deviation in pixels, plus the specification
    assert tables.map2 is not None
    assert np.abs(tables.map1[v] - ref_x[v]).max() <= tol
    assert np.abs(tables.map2[v] - ref_y[v]).max() <= tol


@pytest.mark.parametrize("model_id", ["kannala-brandt", "piecewise-theta"])
def test_distort_tables_invert_undistort_tables(model_id: str) -> None:
    # The distort table of a raw pixel gives its position q in the ideal image;
    # the undistort table's source at q (bilinear in float64 between its four
    # entries) is the raw pixel again, where the four entries are valid.
    kb = _kb()
    model = kb if model_id == "kannala-brandt" else _fitted_piecewise_theta(kb, 1.35)[0]
    und = build_maps(K, model, SIZE, alpha=1.0)
    dis = build_maps(K, model, SIZE, new_camera=und.camera_matrix, direction="distort")
    assert und.map2 is not None and dis.map2 is not None
    rows, cols = np.nonzero(dis.valid)
    qx, qy = dis.map1[dis.valid].astype(np.float64), dis.map2[dis.valid].astype(np.float64)
    x0, y0 = np.floor(qx).astype(int), np.floor(qy).astype(int)
    inside = (x0 >= 0) & (y0 >= 0) & (x0 < SIZE[0] - 1) & (y0 < SIZE[1] - 1)
    x0, y0, qx, qy, rows, cols = (a[inside] for a in (x0, y0, qx, qy, rows, cols))
    corners = [(y0, x0), (y0, x0 + 1), (y0 + 1, x0), (y0 + 1, x0 + 1)]
    usable = np.all([und.valid[c] for c in corners], axis=0)
    assert usable.mean() > 0.95
    fx, fy = qx - x0, qy - y0
    weights = [(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy]
    back_x = sum(w * und.map1[c].astype(np.float64) for w, c in zip(weights, corners, strict=True))
    back_y = sum(w * und.map2[c].astype(np.float64) for w, c in zip(weights, corners, strict=True))
    err = np.hypot(back_x - cols, back_y - rows)[usable]
    # bilinear interpolation of a smooth map over one output pixel: its
    # curvature (well below 0.01 px at this magnification) plus float32 rounding
    assert err.max() < 0.01


@pytest.mark.parametrize("model_id", ["kannala-brandt", "piecewise-theta"])
def test_alpha_one_beyond_90_degrees_stops_at_the_largest_field(model_id: str) -> None:
    # The raw image of K_WIDE reaches about 120 degrees at its corners: no
    # perspective image holds it. alpha = 1 keeps every raw pixel up to the
    # largest field (80 degrees), and the tables never sample beyond it.
    params = {
        "kannala-brandt": KB,
        "piecewise-theta": {"f1": 0.98, "d1": -0.03, "f2": 0.95, "f3": 0.92},
    }
    options = {"theta2": 2.2} if model_id == "piecewise-theta" else {}
    model = make_model(model_id, params[model_id], **options)
    assert isinstance(model, AngularModel)
    assert model.valid_angle() > math.radians(120)
    corner = K_WIDE.normalized_from_pixels(np.array([[0.0, 0.0]]))
    _, corner_ok = model.undistort(corner)
    assert not corner_ok[0]  # the corner's ray is beyond 90 degrees
    region = ValidRegion.of(K_WIDE, model, SIZE)
    assert region.r_valid == pytest.approx(R_LARGEST)
    tables = build_maps(K_WIDE, model, SIZE, alpha=1.0)
    P = tables.camera_matrix
    assert np.isfinite(P).all() and P[0, 0] > 10.0
    # Every valid entry's ray is within the largest field; the entries just
    # inside it (the outer rectangle's edge) reach it: alpha = 1 keeps them all.
    h, w = SIZE[1], SIZE[0]
    jj, ii = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    rays = np.stack([jj, ii, np.ones_like(jj)], axis=-1) @ np.linalg.inv(P).T
    angle = np.degrees(np.arctan2(np.hypot(rays[..., 0], rays[..., 1]), rays[..., 2]))
    assert angle[tables.valid].max() <= LARGEST_FIELD_DEG + 1e-9
    assert angle[tables.valid].max() > LARGEST_FIELD_DEG - 1.0
    # and the raw image's pixels at 80 degrees are inside the alpha = 1 image
    raw = K_WIDE.pixels_from_normalized(
        model.distort_rays(
            np.array([[math.sin(math.radians(79.0)), 0.0, math.cos(math.radians(79.0))]])
        )[0]
    )
    assert 0 <= raw[0, 0] <= w - 1
    direction = build_maps(K_WIDE, model, SIZE, new_camera=P, direction="distort")
    assert direction.valid[round(float(raw[0, 1])), round(float(raw[0, 0]))]
