"""Every calibration target: geometry, detection in rendered images, calibration to the truth.

The images are rendered by :func:`calib.simulate.render_targets` through a known
lens (``r1r2``, whose closed-form inverse keeps the rendering fast), blurred and
noised like a real sensor; the truth is the virtual camera itself. The rendered
sets are made once per session (rendering is the slow part).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import pytest

from calib.calibration import CalibrationResult, calibrate_images
from calib.errors import CalibrationError, InvalidInputError
from calib.models import make_model
from calib.simulate import VirtualCamera, radial_error, render_targets, target_camera
from calib.targets import (
    MIN_PARTIAL_POINTS,
    TARGETS,
    CharucoTarget,
    Detection,
    Target,
    make_target,
    target_from_dict,
    views_from_detections,
)

TRUTH = make_model("r1r2", {"k1": -0.06, "k2": -0.12})
FOCAL = 520.0
SIZE = (640, 480)
VIEWS = 6
#: ChArUco views 3 and 4 see part of the board only: view 3 has its right part
#: covered, view 4 is so close that the board overflows the image, view 5 has its
#: top-left corner covered.
CHARUCO_FILL = (0.6, 0.6, 0.6, 0.95, 1.2, 0.7)
CHARUCO_HIDE = {3: [(400.0, 0.0, 640.0, 480.0)], 5: [(0.0, 0.0, 320.0, 200.0)]}
PARTIAL = (3, 4, 5)


def _targets() -> dict[str, Target]:
    return {
        "chessboard": make_target("chessboard", "9x6", 20.0),
        "charuco": make_target("charuco", "10x7", 20.0, 15.0, "DICT_5X5_100"),
        "circles": make_target("circles", "9x7", 20.0),
        "acircles": make_target("acircles", "4x11", 20.0),
    }


@dataclass
class Rendered:
    target: Target
    camera: VirtualCamera
    images: list[np.ndarray]
    detections: list[Detection]
    fit: CalibrationResult


@pytest.fixture(scope="session")
def rendered() -> dict[str, Rendered]:
    out = {}
    for kind, target in _targets().items():
        charuco = kind == "charuco"
        camera = target_camera(
            TRUTH, target, SIZE, FOCAL, VIEWS, fill=CHARUCO_FILL if charuco else 0.6
        )
        images = render_targets(
            camera,
            target,
            hide=CHARUCO_HIDE if charuco else None,
            blur_sigma=0.6,
            noise_sigma=2.0,
            rng=np.random.default_rng(7),
        )
        named = [(f"{kind}{i}.png", im) for i, im in enumerate(images)]
        detections, fit = calibrate_images(named, target, "r1r2")
        assert isinstance(fit, CalibrationResult)
        out[kind] = Rendered(target, camera, images, detections, fit)
    return out


def test_registry_holds_every_kind() -> None:
    assert set(TARGETS) == {"chessboard", "charuco", "circles", "acircles"}
    for kind, target in _targets().items():
        assert TARGETS[kind] is type(target)
        assert target_from_dict(target.to_dict()) == target


def test_object_points_are_opencvs() -> None:
    targets = _targets()
    # ChArUco: OpenCV's own board gives the corner positions by id.
    charuco = targets["charuco"]
    assert isinstance(charuco, CharucoTarget)
    np.testing.assert_array_equal(
        charuco.object_points(), np.asarray(charuco.board.getChessboardCorners()).reshape(-1, 3)
    )
    # Asymmetric grid: OpenCV's calibration sample builds ((2j + i % 2) s, i s, 0).
    s = 20.0
    expected = [[(2 * j + i % 2) * s, i * s, 0.0] for i in range(11) for j in range(4)]
    assert targets["acircles"].object_points().tolist() == expected
    expected = [[j * s, i * s, 0.0] for i in range(7) for j in range(9)]
    assert targets["circles"].object_points().tolist() == expected
    assert targets["chessboard"].object_points()[:2].tolist() == [[0, 0, 0], [20, 0, 0]]


def _errors(r: Rendered) -> list[np.ndarray]:
    """Detected minus exact pixels per view, the detector's row order aligned to the ids."""
    out = []
    for det, exact in zip(r.detections, r.camera.project(), strict=True):
        assert det.corners is not None and det.ids is not None, det.reason
        err = det.corners - exact[det.ids]
        flipped = det.corners[::-1] - exact[det.ids]  # a symmetric grid may start at either end
        out.append(err if np.abs(err).max() <= np.abs(flipped).max() else flipped)
    return out


@pytest.mark.parametrize("kind", ["chessboard", "charuco", "circles", "acircles"])
def test_detects_rendered_target_to_subpixel(rendered: dict[str, Rendered], kind: str) -> None:
    # Measured (blur 0.6 px, noise 2 grey levels): RMS 0.03 px for the chessboard's
    # sector detector, 0.05-0.06 px for ChArUco corners, 0.02-0.07 px for circle
    # centres, whose blob centroid is biased by perspective (the image of a circle's
    # centre is not the centre of its image ellipse) by up to ~0.1 px. A convention
    # error (half a pixel) or a wrong id would show as errors of 0.5 px and more in
    # every point. Single points stray further: the sector detector put one corner
    # at the board's border, in the steepest view, 0.6 px off.
    for err in _errors(rendered[kind]):
        distance = np.hypot(err[:, 0], err[:, 1])
        assert np.sqrt(np.mean(err**2)) < 0.1
        assert np.quantile(distance, 0.95) < 0.25
        assert distance.max() < 0.7
        assert np.abs(err.mean(axis=0)).max() < 0.12


def test_partly_hidden_charuco_views_are_kept_and_used(rendered: dict[str, Rendered]) -> None:
    r = rendered["charuco"]
    full = len(r.target.object_points())
    counts = [0 if d.ids is None else len(d.ids) for d in r.detections]
    assert all(counts[i] >= MIN_PARTIAL_POINTS for i in range(VIEWS))
    for i in PARTIAL:
        assert counts[i] < 0.75 * full, counts  # a real part of the board is missing
    assert [v.name for v in r.fit.views] == [d.name for d in r.detections]
    assert sum(counts) == r.fit.N


@pytest.mark.parametrize("kind", ["chessboard", "charuco", "circles", "acircles"])
def test_calibrates_to_the_truth(rendered: dict[str, Rendered], kind: str) -> None:
    fit = rendered[kind].fit
    k = fit.intrinsics
    # The truth: fx = fy = 520, principal point at the image centre, r1r2 (-0.06, -0.12).
    # Measured: focal lengths within 0.04 %, principal point within 1.1 px, k1 within
    # 0.003, k2 within 0.004, f(r) within 6e-4 over the radius the points cover.
    assert k.alpha == pytest.approx(FOCAL, rel=2e-3)
    assert k.beta == pytest.approx(FOCAL, rel=2e-3)
    assert abs(k.u0 - (SIZE[0] - 1) / 2) < 2.0 and abs(k.v0 - (SIZE[1] - 1) / 2) < 2.0
    assert fit.model.params["k1"] == pytest.approx(-0.06, abs=0.008)
    assert fit.model.params["k2"] == pytest.approx(-0.12, abs=0.012)
    assert radial_error(fit.model, TRUTH, fit.r_points) < 1.5e-3
    assert fit.rms < 0.12


def test_targets_agree_within_their_standard_deviations(rendered: dict[str, Rendered]) -> None:
    """Every pair of targets gives the same camera matrix within 3 combined standard
    deviations (sqrt(std_a^2 + std_b^2), from each fit's own covariance)."""
    for a, b in itertools.combinations(rendered, 2):
        fa, fb = rendered[a].fit, rendered[b].fit
        for name in ("alpha", "beta", "u0", "v0"):
            va, vb = getattr(fa.intrinsics, name), getattr(fb.intrinsics, name)
            sigma = float(np.hypot(fa.std[name], fb.std[name]))
            assert abs(va - vb) < 3.0 * sigma, f"{a} vs {b}: {name} {va} vs {vb} (sigma {sigma})"


def test_wrong_charuco_pattern_is_named(rendered: dict[str, Rendered]) -> None:
    image = rendered["charuco"].images[0]
    smaller = make_target("charuco", "5x4", 20.0, 15.0, "DICT_5X5_100")
    det = smaller.detect(image, "v0.png")
    assert not det.ok
    assert det.reason is not None and "pattern" in det.reason
    other_dict = make_target("charuco", "10x7", 20.0, 15.0, "DICT_4X4_50")
    det = other_dict.detect(image, "v0.png")
    assert not det.ok and det.reason is not None and "DICT_4X4_50" in det.reason


def test_too_few_corners_are_listed_per_image(rendered: dict[str, Rendered]) -> None:
    r = rendered["charuco"]
    hidden = r.images[0].copy()
    hidden[:, 150:] = 128  # most of the board covered
    det = r.target.detect(hidden, "mostly-hidden.png")
    assert not det.ok and det.reason is not None
    blank = np.full_like(hidden, 200)
    with pytest.raises(CalibrationError) as info:
        calibrate_images(
            [("a.png", r.images[0]), ("mostly-hidden.png", hidden), ("blank.png", blank)],
            r.target,
        )
    message = str(info.value)
    assert "need at least 3" in message and "got 1 of 3" in message
    assert "mostly-hidden.png: " in message and "blank.png: no DICT_5X5_100 markers" in message


@pytest.mark.parametrize("kind", ["circles", "acircles", "chessboard"])
def test_grid_with_another_pattern_is_not_found(rendered: dict[str, Rendered], kind: str) -> None:
    r = rendered[kind]
    cols, rows = r.target.pattern
    other = make_target(kind, f"{cols + 1}x{rows}", 20.0)
    det = other.detect(r.images[0], "v0.png")
    assert not det.ok and det.reason is not None and f"{cols + 1}x{rows}" in det.reason


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("charuco", "10x7", 20.0, 15.0, "DICT_9X9_7"), "unknown ArUco dictionary 'DICT_9X9_7'"),
        (("charuco", "10x7", 20.0, 20.0, "DICT_5X5_100"), "marker size 20 must be smaller"),
        (("charuco", "10x7", 20.0, 25.0, "DICT_5X5_100"), "must be smaller than the square"),
        (("charuco", "10x7", 20.0, None, "DICT_5X5_100"), "marker size"),
        (("charuco", "10x7", 20.0, 15.0, None), "dictionary"),
        (
            ("charuco", "20x20", 20.0, 15.0, "DICT_4X4_50"),
            "200 markers but DICT_4X4_50 has only 50",
        ),
        (("charuco", "2x5", 20.0, 15.0, "DICT_5X5_100"), "at least 3x3 squares"),
        (("charuco", "3x3", 20.0, 15.0, "DICT_5X5_100"), "4 corners, fewer than the 6"),
        (("chessboard", "9x6", 20.0, 15.0, None), "only apply to a charuco target"),
        (("circles", "9x6", 20.0, None, "DICT_5X5_100"), "only apply to a charuco target"),
        (("dots", "9x6", 20.0, None, None), "unknown target 'dots'"),
        (("acircles", "4x11", 0.0, None, None), "square size"),
        (("acircles", "4", 1.0, None, None), "pattern"),
    ],
)
def test_bad_target_descriptions_are_refused(args: tuple[Any, ...], message: str) -> None:
    with pytest.raises(InvalidInputError, match=message):
        make_target(*args)


def test_detection_keeps_ids_and_takes_the_upload_name(rendered: dict[str, Rendered]) -> None:
    det = rendered["charuco"].detections[3]
    record = det.to_dict(name=False)
    assert "name" not in record
    back = Detection.from_dict(record, name="another-upload.png")
    assert back.name == "another-upload.png"
    assert back.ids is not None and det.ids is not None
    np.testing.assert_array_equal(back.ids, det.ids)
    # A record stored before ids existed (a full chessboard) gets ids 0..n-1.
    old = {"name": "a.png", "image_size": [640, 480], "corners": [[1.0, 2.0]] * 54}
    assert Detection.from_dict(old).ids.tolist() == list(range(54))  # type: ignore[union-attr]
    with pytest.raises(InvalidInputError, match="ids"):
        Detection.from_dict({**record, "ids": [1, 2]})


def test_views_use_the_object_points_of_the_ids_found(rendered: dict[str, Rendered]) -> None:
    r = rendered["charuco"]
    views, size = views_from_detections(r.detections, r.target)
    assert size == SIZE
    obj = r.target.object_points()
    for view, det in zip(views, r.detections, strict=True):
        np.testing.assert_array_equal(view.object_points, obj[det.ids])
    bad = Detection("bad.png", SIZE, np.zeros((2, 2)), None, np.array([0, 10_000]))
    with pytest.raises(InvalidInputError, match="point ids outside"):
        views_from_detections([bad, *r.detections], r.target)


def test_circles_draw_anti_aliased() -> None:
    image, margin = make_target("circles", "3x3", 10.0).draw(4.0)
    levels = np.unique(image)
    assert 0 in levels and 255 in levels and len(levels) > 10  # edge pixels in between
    # The centre of circle 0 is target (0, 0): pixel (margin * ppu - 0.5, ...).
    crop = int(1.5 * margin * 4)  # circle 0 only (circle 1 is at 79.5)
    moments = cv2.moments(255 - image[:crop, :crop])
    cx, cy = moments["m10"] / moments["m00"], moments["m01"] / moments["m00"]
    assert cx == pytest.approx(margin * 4 - 0.5, abs=0.02)
    assert cy == pytest.approx(margin * 4 - 0.5, abs=0.02)


def test_report_draws_partial_views(rendered: dict[str, Rendered]) -> None:
    """Coverage and residual figures of a ChArUco calibration whose views see different
    parts of the board: every view's own points, counted once."""
    from calib.report import make_report

    r = rendered["charuco"]
    views, _ = views_from_detections(r.detections, r.target)
    report = make_report(
        r.fit.to_profile(),
        result=r.fit,
        views=views,
        image=r.images[3],
        image_name=r.detections[3].name,
    )
    keys = [f.key for f in report.figures]
    assert {"residual_vectors", "residual_stats", "coverage", "image"} <= set(keys), keys
    assert report.missing == ()
    assert "straight to" in report.figure("image").caption  # rows of a partial view drawn


def test_legacy_charuco_boards() -> None:
    """A board drawn by OpenCV before 4.6 (even row count): its corners are found only
    with ``legacy``, and the detector says so otherwise."""
    legacy = make_target("charuco", "10x8", 20.0, 15.0, "DICT_5X5_100", legacy=True)
    today = make_target("charuco", "10x8", 20.0, 15.0, "DICT_5X5_100")
    assert legacy.description != today.description
    assert target_from_dict(legacy.to_dict()) == legacy
    camera = target_camera(TRUTH, legacy, SIZE, FOCAL, 3, fill=0.6)
    image = render_targets(camera, legacy, views=[0], blur_sigma=0.5)[0]
    found = legacy.detect(image, "legacy.png")
    assert found.corners is not None and found.ids is not None
    err = found.corners - camera.project()[0][found.ids]
    assert len(found.ids) > 50 and np.abs(err).max() < 0.35
    missed = today.detect(image, "legacy.png")
    assert not missed.ok and missed.reason is not None and "legacy pattern" in missed.reason
    with pytest.raises(InvalidInputError, match="legacy only apply to a charuco"):
        make_target("circles", "4x4", 1.0, legacy=True)


def test_charuco_pattern_of_the_wrong_size_is_named_not_the_legacy_layout() -> None:
    """A 6x4 board read as 10x8 (ids 0..11 all inside the 10x8 range, so no id is out of
    place): the legacy layout finds no corners either, so the message is about the
    pattern; the same board read in the wrong layout is still told to change the layout."""
    small = make_target("charuco", "6x4", 20.0, 15.0, "DICT_5X5_100")
    camera = target_camera(TRUTH, small, SIZE, FOCAL, 3, fill=0.6)
    image = render_targets(camera, small, views=[0], blur_sigma=0.5)[0]
    wrong = make_target("charuco", "10x8", 20.0, 15.0, "DICT_5X5_100").detect(image, "a.png")
    assert not wrong.ok and wrong.reason is not None
    assert "does the pattern" in wrong.reason and "10x8" in wrong.reason
    assert "legacy" not in wrong.reason
    layout = make_target("charuco", "6x4", 20.0, 15.0, "DICT_5X5_100", legacy=True)
    missed = layout.detect(image, "a.png")
    assert not missed.ok and missed.reason is not None and "leave out the legacy" in missed.reason
