"""Tests of calib.calibration.gate: the policy's named thresholds and the verdict's reasons."""

from __future__ import annotations

import json

import numpy as np
import pytest

from calib.calibration import (
    FAIL,
    PASS,
    WARN,
    CalibrationResult,
    QualityPolicy,
    Verdict,
    assess,
    calibrate,
)
from calib.errors import InvalidParameterError
from calib.simulate import virtual_camera
from tests.support.lenses import simulated_calibration


@pytest.fixture(scope="module")
def fit() -> CalibrationResult:
    result = simulated_calibration(1, 0.3, 2, "r2r4")
    assert isinstance(result, CalibrationResult)
    return result


def test_every_threshold_is_named_and_checked() -> None:
    policy = QualityPolicy().with_overrides({"fail_rms_px": "3", "min_distinct_poses": 4})
    assert policy.fail_rms_px == 3.0 and policy.min_distinct_poses == 4
    with pytest.raises(InvalidParameterError, match=r"unknown quality threshold.*fail_rms_px"):
        QualityPolicy().with_overrides({"fail_rms": 3})
    with pytest.raises(InvalidParameterError, match="fail_rms_px"):
        QualityPolicy().with_overrides({"fail_rms_px": "high"})
    with pytest.raises(InvalidParameterError, match="finite"):
        QualityPolicy(fail_rms_px=float("nan"))


def test_reasons_carry_value_and_threshold(fit: CalibrationResult) -> None:
    assert assess(fit).status == PASS
    strict = assess(fit, QualityPolicy(warn_rms_px=0.1, fail_rms_px=10.0))
    assert strict.status == WARN
    (reason,) = [r for r in strict.reasons if r.check == "rms"]
    assert reason.level == WARN and reason.threshold == 0.1
    assert reason.value == pytest.approx(fit.rms)
    failing = assess(fit, QualityPolicy(warn_rms_px=0.05, fail_rms_px=0.1))
    assert failing.status == FAIL and failing.failures[0].check == "rms"
    assert "inlier RMS" in failing.summary()


def test_verdict_json_round_trip(fit: CalibrationResult) -> None:
    verdict = assess(fit, QualityPolicy(warn_min_tilt_deg=89.0))
    assert verdict.status == WARN
    back = Verdict.from_dict(json.loads(json.dumps(verdict.to_dict(), allow_nan=False)))
    assert back == verdict
    result = CalibrationResult.from_dict(json.loads(json.dumps(fit.to_dict(), allow_nan=False)))
    assert result.verdict == fit.verdict


def test_implausible_cameras_fail_by_name(fit: CalibrationResult) -> None:
    from dataclasses import replace

    from calib.camera import Intrinsics

    k = fit.intrinsics
    skewed = replace(fit, intrinsics=Intrinsics(k.alpha, 0.5 * k.alpha, k.beta, k.u0, k.v0))
    assert {r.check for r in assess(skewed).failures} >= {"skew"}
    squashed = replace(fit, intrinsics=Intrinsics(k.alpha, k.gamma, 2 * k.alpha, k.u0, k.v0))
    assert {r.check for r in assess(squashed).failures} >= {"aspect"}
    offset = replace(fit, intrinsics=Intrinsics(k.alpha, k.gamma, k.beta, 0.0, k.v0))
    assert {r.check for r in assess(offset).failures} >= {"principal_point"}
    long = replace(fit, intrinsics=Intrinsics(1e5, 0.0, 1e5, k.u0, k.v0))
    assert {r.check for r in assess(long).failures} >= {"focal"}


def test_duplicate_views_are_found_by_their_corners() -> None:
    # Camera 1's five poses plus a copy of view 2 with 0.05 px noise (the same
    # corners: a duplicate) and a copy of view 3 with its points in reverse order
    # (the same corners, but not the same target points in the same order: not
    # compared). Reference: the median corner distance computed here directly.
    from calib.targets import View

    cam = virtual_camera(1)
    rng = np.random.default_rng(5)
    views = cam.views(0.3, rng)
    near = views[2].image_points + rng.normal(0, 0.05, views[2].image_points.shape)
    views.append(View("copy", views[2].object_points, near))
    views.append(View("reversed", views[3].object_points[::-1], views[3].image_points[::-1]))
    result = calibrate(views, cam.image_size, "r2r4", outlier_rejection=False)
    assert isinstance(result, CalibrationResult)
    (reason,) = [r for r in result.verdict.reasons if r.check == "duplicate_views"]
    expected = float(np.median(np.hypot(*(near - views[2].image_points).T)))
    assert reason.value == pytest.approx(expected, rel=1e-12)
    assert "'copy' ~ 'view3'" in reason.message and "reversed" not in reason.message


def test_a_verdict_summary_names_each_level_once_and_each_check() -> None:
    """The job's error line (issue 22: it read "fail: fail std(alpha)"): each level once,
    failures first, each finding with its check's name."""
    from calib.calibration.verdict import FAIL, WARN, Reason, Verdict

    verdict = Verdict.of(
        [
            Reason("skew", WARN, 0.02, 0.01, "|gamma| / alpha 0.02 > 0.01"),
            Reason("focal_std", FAIL, 0.07, 0.05, "std(alpha) / alpha 0.07 > 0.05"),
            Reason("tilt", WARN, 12.0, 15.0, "largest board tilt 12 < 15"),
        ]
    )
    line = verdict.summary()
    assert line == (
        "fail: std(alpha) / alpha 0.07 > 0.05 [focal_std]; "
        "warn: |gamma| / alpha 0.02 > 0.01 [skew]; largest board tilt 12 < 15 [tilt]"
    )
    assert line.count("fail") == 1 and line.count("warn") == 1
    assert Verdict.of([]).summary() == "pass"


def _row_displaced(shift_px: float, seed: int) -> tuple[CalibrationResult, np.ndarray]:
    """Camera 1 with one board row (the 6th of 16, view 3) moved down by ``shift_px``."""
    cam = virtual_camera(1)
    views = cam.views(0.3, np.random.default_rng(seed))
    v = views[2]
    row = np.isclose(v.object_points[:, 1], np.unique(v.object_points[:, 1])[5])
    uv = v.image_points.copy()
    uv[row, 1] += shift_px
    views[2] = type(v)(v.name, v.object_points, uv)
    result = calibrate(views, cam.image_size, "r2r4")
    assert isinstance(result, CalibrationResult)
    return result, row


def test_a_displaced_board_row_is_named_and_clean_views_are_not(fit: CalibrationResult) -> None:
    # Independent construction: the simulator's exact corners with 0.3 px noise, one row
    # of one board moved by a known 2 px. Its mean residual is what the fit cannot absorb
    # of that shift (at least half of it: 16 of 1280 corners), plus the mean of the row's
    # noise (0.3 px / sqrt(16) per coordinate: within 0.25 px at 3 sigma).
    assert "row_column_structure" not in {r.check for r in assess(fit).reasons}
    shifted, row = _row_displaced(2.0, 2)
    verdict = assess(shifted)
    (reason,) = [r for r in verdict.reasons if r.check == "row_column_structure"]
    assert reason.level == WARN and reason.threshold == QualityPolicy().warn_line_offset_ratio
    assert "view 3, row 6 of 16" in reason.message
    start = shifted.view_starts[2]
    others = np.ones(len(shifted.residuals), dtype=bool)
    others[start : start + len(row)][row] = False
    rest = np.sqrt(np.mean(np.sum(shifted.residuals[others] ** 2, axis=1)))
    assert 0.5 * 2.0 / rest < reason.value < (2.0 + 0.25) / rest
    # a shift below the noise's RMS is not named (0.3 px per coordinate: RMS 0.42 px)
    small, _ = _row_displaced(0.3, 2)
    assert "row_column_structure" not in {r.check for r in assess(small).reasons}
