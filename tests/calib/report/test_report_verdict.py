"""The report shows the quality gate's verdict first and the rejected corners (issue 11)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from calib.calibration import CalibrationResult, QualityPolicy, assess, calibrate
from calib.models import make_model
from calib.report import make_report
from calib.simulate import chessboard_camera
from calib.targets import View


def _fit_with_outliers() -> CalibrationResult:
    cam = chessboard_camera(make_model("r2r4", {"k1": -0.25, "k2": 0.08}), views=6)
    views = cam.views(0.2, np.random.default_rng(5))
    moved = views[0].image_points.copy()
    moved[[3, 17]] += 12.0
    views[0] = View(views[0].name, views[0].object_points, moved)
    fit = calibrate(views, cam.image_size, "piecewise")
    assert isinstance(fit, CalibrationResult)
    return fit


def test_report_needs_no_images_and_marks_outliers_and_verdict() -> None:
    fit = _fit_with_outliers()
    assert fit.n_outliers >= 2
    report = make_report(fit.to_profile(), result=fit)  # no views: the result keeps them
    assert "residual_vectors" in [f.key for f in report.figures]
    assert "rejected" in report.figure("residual_vectors").caption
    page = report.html()
    assert page.index('id="verdict"') < page.index("<nav>")  # the verdict comes first
    assert f"Quality gate: {fit.verdict.status.upper()}" in page  # type: ignore[union-attr]
    outliers = dict(report.summary)["outliers"]
    assert outliers.startswith(f"{fit.n_outliers} corners rejected")


def test_a_failed_verdict_is_red_with_its_reasons() -> None:
    fit = _fit_with_outliers()
    failed = replace(fit, verdict=assess(fit, QualityPolicy(warn_rms_px=0.01, fail_rms_px=0.02)))
    page = make_report(failed.to_profile(), result=failed).html()
    assert 'class="verdict fail"' in page and "[rms]" in page and "must not be served" in page
    # From the profile alone (its quality records the verdict) the same box is drawn.
    alone = make_report(failed.to_profile()).html()
    assert 'class="verdict fail"' in alone
