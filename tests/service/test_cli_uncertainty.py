"""Tests of ``undistort uncertainty``, ``undistort verify`` and ``undistort diff``.

References are the library calls the commands wrap (calib.checks.uncertainty,
calib.checks.verify, calib.checks.diff) on the same inputs; the tests check the command layer:
arguments, stdin and JSON forms, exit codes and errors.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from calib.calibration import CalibrationResult, calibrate
from calib.checks.diff import projection_diff
from calib.checks.uncertainty import projection_uncertainty, uncertainty_grid
from calib.models import make_model
from calib.profiles import Profile
from calib.simulate import chessboard_camera, render_chessboards
from calib.targets import View
from calib.targets.pointsfile import PointsFile, points_file
from service.cli import main

LENS = make_model("r2r4", {"k1": -0.3, "k2": 0.1})
CAMERA = chessboard_camera(LENS, views=6)


@pytest.fixture(scope="module")
def fitted(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A profile calibrated from noisy views of CAMERA (it has a covariance)."""
    result = calibrate(CAMERA.views(0.2, np.random.default_rng(4)), CAMERA.image_size, "r2r4")
    assert isinstance(result, CalibrationResult)
    path = tmp_path_factory.mktemp("profiles") / "fitted.json"
    result.to_profile().save(path)
    return path


def _points(views: list[View]) -> PointsFile:
    return points_file(
        CAMERA.image_size, CAMERA.object_points, [(v.name, v.image_points) for v in views]
    )


def run(argv: list[str], monkeypatch: pytest.MonkeyPatch, stdin: str = "") -> int:
    monkeypatch.setattr("sys.stdin", io.StringIO(stdin))
    return main(argv)


def test_uncertainty_grid_json_matches_the_library(
    fitted: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    assert run(["uncertainty", str(fitted), "--grid", "7x5", "--json"], monkeypatch) == 0
    out = json.loads(capsys.readouterr().out)
    expected = uncertainty_grid(Profile.load(fitted), (7, 5))
    assert out["pixels"] == expected.pixels.reshape(-1, 2).tolist()
    np.testing.assert_allclose(out["sigma"], expected.sigma.ravel(), rtol=1e-12)


def test_uncertainty_of_stdin_pixels_lines_and_json(
    fitted: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    expected = projection_uncertainty(Profile.load(fitted), [[10.0, 20.0], [320.0, 240.0]])
    assert run(["uncertainty", str(fitted)], monkeypatch, "10 20\n320 240\n") == 0
    rows = [line.split() for line in capsys.readouterr().out.splitlines()]
    np.testing.assert_allclose([float(r[2]) for r in rows], expected, rtol=1e-5)
    assert run(["uncertainty", str(fitted)], monkeypatch, "[[10, 20], [320, 240]]") == 0
    out = json.loads(capsys.readouterr().out)
    np.testing.assert_allclose(out["sigma"], expected, rtol=1e-12)
    # at twice the size the same pixel positions are other rays; the command passes --size on
    assert run(["uncertainty", str(fitted), "--size", "1280x960"], monkeypatch, "640 480") == 0


def test_uncertainty_errors(
    fitted: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    bare = tmp_path / "bare.json"
    Profile(CAMERA.intrinsics, LENS, CAMERA.image_size).save(bare)
    assert run(["uncertainty", str(bare), "--grid", "4x4"], monkeypatch) == 2
    assert "no parameter covariance" in capsys.readouterr().err
    assert run(["uncertainty", str(fitted), "--grid", "1x4"], monkeypatch) == 2
    assert "--grid" in capsys.readouterr().err
    assert run(["uncertainty", str(fitted)], monkeypatch, "1 2 3\n") == 2
    assert "line 1" in capsys.readouterr().err


def test_verify_points_file_exit_codes(
    fitted: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    views = CAMERA.views(0.2, np.random.default_rng(9))[:2]
    good = tmp_path / "good.json"
    _points(views).save(good)
    assert run(["verify", str(fitted), "--points", str(good), "--json"], monkeypatch) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["verdict"] == "pass" and out["rms"] < 0.5
    # The camera refocused by 10 %: the same poses seen with longer focal lengths.
    K = CAMERA.intrinsics
    moved = type(CAMERA)(
        type(K)(K.alpha * 1.1, 0.0, K.beta * 1.1, K.u0, K.v0),
        LENS,
        CAMERA.rvecs,
        CAMERA.tvecs,
        CAMERA.object_points,
        CAMERA.image_size,
    )
    bad = tmp_path / "bad.json"
    _points(moved.views()[:2]).save(bad)
    code = run(["verify", str(fitted), "--points", str(bad), "--max-rms", "0.3"], monkeypatch)
    text = capsys.readouterr().out
    assert code == 1 and text.startswith("verify: fail")


def test_verify_images_and_argument_errors(
    fitted: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    image = render_chessboards(CAMERA, (9, 6), 25.0, views=[2], supersample=1, blur_sigma=0.5)[0]
    path = tmp_path / "board.png"
    cv2.imwrite(str(path), image)
    argv = ["verify", str(fitted), str(path), "--pattern", "9x6", "--square", "25", "--json"]
    assert run(argv, monkeypatch) == 0
    assert json.loads(capsys.readouterr().out)["verdict"] == "pass"
    assert run(["verify", str(fitted), str(path)], monkeypatch) == 2
    assert "--pattern" in capsys.readouterr().err
    assert (
        run(
            [
                "verify",
                str(fitted),
                str(path),
                "--pattern",
                "9x6",
                "--square",
                "25",
                "--max-rms",
                "-1",
            ],
            monkeypatch,
        )
        == 2
    )
    assert "max_rms_px" in capsys.readouterr().err


def test_diff_json_matches_the_library(
    fitted: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    other = tmp_path / "other.json"
    a = Profile.load(fitted)
    Profile(
        a.intrinsics, make_model("r2r4", {"k1": -0.25, "k2": 0.1}), a.image_size, {}, a.covariance
    ).save(other)
    assert run(["diff", str(fitted), str(other), "--grid", "9x7", "--json"], monkeypatch) == 0
    out = json.loads(capsys.readouterr().out)
    expected = projection_diff(a, Profile.load(other), grid=(9, 7))
    assert out["median"] == pytest.approx(expected.stats()["median"], rel=1e-12)
    assert {"median", "p95", "max", "difference", "pixels"} <= set(out)
    assert out["covered"]["max"] <= out["max"]
    assert run(["diff", str(fitted), str(tmp_path / "missing.json")], monkeypatch) == 2
    assert "cannot read profile" in capsys.readouterr().err
    assert run(["diff", str(fitted), str(other), "--size", "0x3"], monkeypatch) == 2
