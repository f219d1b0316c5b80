"""The calibration report: every figure drawn, one self-contained page, no plotting at import."""

from __future__ import annotations

import re
import subprocess
import sys
from functools import cache
from pathlib import Path

import cv2
import numpy as np
import pytest

from calib.calibration import CalibrationResult, ModelComparison, calibrate, calibrate_images
from calib.camera import Intrinsics
from calib.errors import InvalidInputError
from calib.models import make_model
from calib.profiles import Profile
from calib.report import Report, make_report, radial_function
from calib.simulate import VirtualCamera, chessboard_camera
from calib.targets import ChessboardTarget, View, load_image, views_from_detections
from tests.support.boards import render_chessboard

PATTERN = (9, 6)
SQUARE = 1.0
LENS = make_model("r2r4", {"k1": -0.18, "k2": 0.05})
ALL_FIGURES = [
    "radial",
    "lines",
    "residual_vectors",
    "residual_stats",
    "residual_structure",
    "coverage",
    "image",
    "uncertainty",
    "diff",
]


@cache
def _camera() -> VirtualCamera:
    return chessboard_camera(LENS, PATTERN, SQUARE, views=5)


@cache
def _comparison() -> tuple[ModelComparison, list]:
    cam = _camera()
    views = cam.views(0.1, np.random.default_rng(3))
    result = calibrate(views, cam.image_size, "all")
    assert isinstance(result, ModelComparison)
    return result, views


@cache
def _full_report() -> Report:
    result, views = _comparison()
    image = render_chessboard(_camera(), 0, PATTERN, SQUARE)
    return make_report(
        result.best.to_profile(),
        result=result,
        views=views,
        image=image,
        image_name=views[0].name,
        truth=_camera(),
        previous=result.fits["r2r4"].to_profile(),
        title="simulated camera",
    )


def _decode(png: bytes) -> np.ndarray:
    image = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_UNCHANGED)
    assert image is not None, "not a PNG"
    return image


def test_full_report_draws_every_figure() -> None:
    report = _full_report()
    assert [f.key for f in report.figures] == ALL_FIGURES
    assert report.missing == ()
    for fig in report.figures:
        image = _decode(fig.png)
        assert image.shape[0] > 150 and image.shape[1] > 500, fig.key
        # a drawn figure is not a blank canvas
        assert float(np.std(image[..., :3])) > 5.0, fig.key


def test_html_is_self_contained() -> None:
    page = _full_report().html()
    assert page.startswith("<!DOCTYPE html>")
    assert page.count('src="data:image/png;base64,') == len(ALL_FIGURES)
    # no external asset of any kind: every src and href is a data: URI or an anchor
    assert re.findall(r'src="(?!data:)', page) == []
    assert re.findall(r'href="(?!data:|#)', page) == []
    assert "<script" not in page and "url(" not in page and "@import" not in page


def test_selection_table_lists_every_fit_and_the_winner() -> None:
    result, _ = _comparison()
    report = _full_report()
    selection = report.table("Model selection")
    assert selection.column("fit") == list(result.fits)
    winners = [r.cells[0].text for r in selection.rows if r.kind == "winner"]
    # marked: the GAIC winner and the 'auto' choice (GAIC's among closed-form inverses)
    assert set(winners) == {
        result.selection[k] for k in ("gaic", "auto") if result.selection.get(k)
    }
    assert f"{result.best.gaic:.4f}" in selection.column("GAIC")
    std = report.table("Parameters and standard deviations")
    assert any(a.endswith(f"± {result.best.std['alpha']:.2g}") for a in std.column("alpha"))
    for name in result.best.model.param_names:
        assert any(f"{name} " in d for d in std.column("distortion"))
    # and the page shows them: a swatch before each fit's name, the winner's row marked
    page = report.html()
    for key in result.fits:
        assert f"</span>{key}</td>" in page
    winner_row = re.search(r'<tr class="winner">(.*?)</tr>', page)
    assert winner_row is not None and result.selection["gaic"] in winner_row.group(1)


def test_profile_alone_draws_what_it_can_and_says_what_is_missing() -> None:
    profile = Profile(Intrinsics(500.0, 0.0, 500.0, 319.5, 239.5), LENS, (640, 480))
    report = make_report(profile)
    assert [f.key for f in report.figures] == ["radial", "lines"]
    missing = dict(report.missing)
    assert set(missing) == {
        "Residual vectors over the image",
        "Per-view RMS",
        "Residual structure",
        "Corner coverage",
        "Before/after image",
        "Projection uncertainty",
    }
    assert "Not drawn" in report.html()


def test_profile_quality_gives_per_view_bars() -> None:
    result, _ = _comparison()
    report = make_report(result.best.to_profile())
    assert "residual_stats" in [f.key for f in report.figures]
    assert "residual_vectors" not in [f.key for f in report.figures]


def test_summary_names_the_profile_fit_and_rms() -> None:
    result, _ = _comparison()
    summary = dict(_full_report().summary)
    assert summary["model"].startswith(result.best.name)
    assert summary["RMS"].startswith(f"{result.best.rms:.4f} px")


def test_warns_when_the_model_is_not_valid_to_the_corners() -> None:
    # f(r) = 1 - 0.5 r^2: r f(r) turns over at r = sqrt(2/3) = 0.816, inside the corner radius
    lens = make_model("r2r4", {"k1": -0.5, "k2": 0.0})
    profile = Profile(Intrinsics(300.0, 0.0, 300.0, 319.5, 239.5), lens, (640, 480))
    report = make_report(profile)
    assert any("stops increasing at r = 0.8165" in w for w in report.warnings)


def test_rejects_views_of_another_calibration() -> None:
    result, views = _comparison()
    with pytest.raises(InvalidInputError, match="not those of the result"):
        make_report(result.best.to_profile(), result=result, views=views[:-1])


def test_rejects_an_image_of_another_size() -> None:
    result, _ = _comparison()
    with pytest.raises(InvalidInputError, match="image is"):
        make_report(result.best.to_profile(), image=np.zeros((10, 20), np.uint8))


def test_radial_function_matches_the_model() -> None:
    r = np.linspace(0.0, 0.8, 9)
    np.testing.assert_allclose(radial_function(LENS, r), 1 - 0.18 * r**2 + 0.05 * r**4)


def test_calib_does_not_import_matplotlib() -> None:
    code = (
        "import sys, calib, calib.report, calib.calibration.calibrate, calib.simulate, calib.maps; "
        "sys.exit('matplotlib' in sys.modules)"
    )
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0


def test_truth_as_a_profile_is_the_reference() -> None:
    result, _ = _comparison()
    cam = _camera()
    truth = Profile(cam.intrinsics, cam.model, cam.image_size)
    report = make_report(result.best.to_profile(), result=result, truth=truth)
    assert "distorted by truth" in report.figure("lines").caption
    assert "minus that of truth" in report.figure("radial").caption


@pytest.mark.realdata
def test_real_board_rows_are_straight_after_undistortion(shared_data: Path) -> None:
    """OpenCV's sample left camera (13 photographs of a 9x6 board): visible barrel distortion."""
    paths = sorted((shared_data / "opencv-left").glob("left*.jpg"))
    images = [(p.name, load_image(p)) for p in paths]
    board = ChessboardTarget((9, 6), 1.0)
    detections, result = calibrate_images(images, board, "piecewise")
    assert isinstance(result, CalibrationResult)
    views, _ = views_from_detections(detections, board)
    name, image = images[0]
    report = make_report(
        result.to_profile(), result=result, views=views, image=image, image_name=name
    )
    assert [f.key for f in report.figures] == [k for k in ALL_FIGURES if k != "diff"]
    caption = report.figure("image").caption
    found = re.search(r"straight to ([\d.]+) px, before ([\d.]+) px", caption)
    assert found is not None, caption
    after, before = (float(v) for v in found.groups())
    # the raw rows bow by ~1.7 px; undistorted, what is left is the corner noise (~0.2 px)
    assert before > 1.0 and after < before / 4
    # the boards of these photographs stay in the middle of the image
    assert any("reach only" in w for w in report.warnings)


def test_warns_when_the_result_is_not_the_profiles() -> None:
    result, views = _comparison()
    other = Profile(Intrinsics(500.0, 0.0, 500.0, 319.5, 239.5), LENS, _camera().image_size)
    report = make_report(other, result=result, views=views)
    assert any("no fit equal to the profile" in w for w in report.warnings)
    assert "residual_vectors" not in [f.key for f in report.figures]


def test_html_escapes_every_value() -> None:
    # a title and an image name are caller text: they reach the page escaped (Jinja2 autoescape)
    profile = Profile(Intrinsics(500.0, 0.0, 500.0, 319.5, 239.5), LENS, (640, 480))
    page = make_report(profile, title='<script>alert("x")</script>').html()
    assert "<script" not in page
    assert "&lt;script&gt;alert(&#34;x&#34;)&lt;/script&gt;" in page


def test_uncertainty_and_diff_figures() -> None:
    """Figure 7 needs the profile's covariance, figure 8 a previous calibration; their
    captions carry the numbers of calib.checks.uncertainty / calib.checks.diff on the same profiles."""
    from calib.checks.diff import projection_diff

    result, _ = _comparison()
    figures = {f.key: f for f in _full_report().figures}
    expected = projection_diff(
        result.fits["r2r4"].to_profile(), result.best.to_profile(), grid=(64, 48)
    ).stats()
    assert f"{expected['median']:.3g} px" in figures["diff"].caption
    assert "σ = " in figures["uncertainty"].caption
    best = result.best
    bare = make_report(Profile(best.intrinsics, best.model, best.image_size))
    missing = dict(bare.missing)
    assert "covariance" in missing["Projection uncertainty"]
    assert "diff" not in [f.key for f in bare.figures]  # nothing to compare with


def test_a_pass_beside_warnings_says_there_is_something_to_check() -> None:
    """A profile the gate passed (its quality records the verdict) whose lens folds inside
    the image (a warning of the report): the banner must not say that every check passed."""
    lens = make_model("r2r4", {"k1": -0.5, "k2": 0.0})  # turns over at r = 0.816 < the corners
    passed = {"verdict": {"status": "pass", "reasons": []}}
    wide = Intrinsics(300.0, 0.0, 300.0, 319.5, 239.5)
    report = make_report(Profile(wide, lens, (640, 480), passed))
    assert report.warnings, "the lens was meant to fold inside the image"
    page = report.html()
    assert "Quality gate: PASS" in page and "every check passed" not in page
    n = len(report.warnings)
    assert f"{n} point{'s' if n > 1 else ''} below to check before use" in page
    clean = make_report(Profile(_camera().intrinsics, LENS, _camera().image_size, passed))
    assert not clean.warnings and "every check passed" in clean.html()


def test_the_optimiser_row_says_why_it_stopped_in_words() -> None:
    """Not scipy's termination text: the status code in words (calib.report.text.STOP_REASONS)."""
    from calib.report.text import STOP_REASONS

    result, _ = _comparison()
    row = dict(_full_report().summary)["optimiser"]
    status = result.best.convergence.status
    assert STOP_REASONS[status] in row
    assert result.best.convergence.message not in row


def test_lines_without_a_truth_are_disagreement_not_error() -> None:
    """Without the true lens the other fits are compared with the chosen one: the caption says
    so; with the truth (the full report's) the deviation is from the true lines."""
    result, _ = _comparison()
    alone = make_report(result.best.to_profile(), result=result).figure("lines").caption
    assert "No true lens is known" in alone and "not errors" in alone
    assert "true line" not in alone
    assert "true line" in _full_report().figure("lines").caption


def test_heatmap_scale_has_a_floor_and_follows_the_data_region() -> None:
    """Identical calibrations (1e-13 px noise) draw one colour; a scale over the data region
    is not set by the extrapolated corners (values computed here with numpy)."""
    from calib.report.axes import SCALE_FLOOR_PX, colour_top

    rng = np.random.default_rng(0)
    noise = rng.random((12, 16)) * 1e-13
    assert colour_top(noise) == SCALE_FLOOR_PX
    values = rng.random((12, 16)) * 0.5
    values[0, 0], values[-1, -1] = 60.0, np.nan  # a corner far outside the data
    focus = np.zeros_like(values, dtype=bool)
    focus[3:9, 4:12] = True
    assert colour_top(values, focus) == float(values[3:9, 4:12].max())
    assert colour_top(values) == 60.0


def test_diff_heatmap_of_identical_profiles_is_one_colour() -> None:
    """The PNG of a profile against itself: no rings (a 60x40 px patch in the middle of the
    plotted image holds a single colour)."""
    from calib.checks.diff import projection_diff
    from calib.report.trust_figures import diff_png

    result, _ = _comparison()
    bare = result.best.to_profile()
    bare = Profile(bare.intrinsics, bare.model, bare.image_size)  # no coverage: no contour
    png = diff_png(projection_diff(bare, bare))
    image = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    h, w = image.shape[:2]
    patch = image[h // 2 - 20 : h // 2 + 20, w // 2 - 60 : w // 2]  # left of the colour bar
    assert len(np.unique(patch.reshape(-1, 3), axis=0)) == 1


def test_structure_figure_shows_border_rows_and_what_the_gate_names() -> None:
    result, views = _comparison()
    clean = _full_report().figure("residual_structure")
    # reference: the border of a 9x6 board by corner index, computed here independently
    ids = np.concatenate([np.arange(len(v.object_points)) for v in views])
    border = (ids % 9 == 0) | (ids % 9 == 8) | (ids // 9 == 0) | (ids // 9 == 5)
    res = result.best.residuals
    border_rms = float(np.sqrt(np.mean(np.sum(res[border] ** 2, axis=1))))
    assert f"boards' border corners ({border_rms:.3g} px)" in clean.caption
    assert "The gate names no structure." in clean.caption
    # one board row of view 2 moved by a known 1.5 px (10x the 0.1 px noise): named
    shifted = list(views)
    v = shifted[1]
    row = np.isclose(v.object_points[:, 1], np.unique(v.object_points[:, 1])[3])
    uv = v.image_points.copy()
    uv[row, 0] += 1.5
    shifted[1] = View(v.name, v.object_points, uv)
    fit = calibrate(shifted, _camera().image_size, "r2r4")
    assert isinstance(fit, CalibrationResult)
    figure = make_report(fit.to_profile(), result=fit, views=shifted).figure("residual_structure")
    assert "row_column_structure (" in figure.caption
    assert "Largest: view 2, row 4 of 6" in figure.caption
    image = _decode(figure.png)
    assert image.shape[1] > 500 and float(np.std(image[..., :3])) > 5.0
