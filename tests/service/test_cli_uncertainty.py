"""Tests of ``undistort uncertainty``, ``undistort verify`` and ``undistort diff``.

References are the library calls the commands wrap (calib.checks.uncertainty,
calib.checks.verify, calib.checks.diff) on the same inputs; the tests check the command layer:
arguments, stdin and JSON forms, exit codes and errors.
"""

from __future__ import annotations

import io
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest

from calib.calibration import CalibrationResult, ModelComparison, calibrate
from calib.calibration.results import result_from_dict
from calib.checks.diff import projection_diff
from calib.checks.uncertainty import (
    candidate_profiles,
    model_error,
    projection_uncertainty,
    uncertainty_grid,
)
from calib.jsonsafe import json_safe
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


@dataclass
class Ran:
    """What one ``undistort`` command did: its exit code and what it wrote."""

    code: int
    out: str
    err: str


Cli = Callable[..., Ran]


@pytest.fixture
def cli(capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> Cli:
    """``undistort`` run in this process on ``argv``, with ``stdin`` as its standard input."""

    def run(argv: list[str], stdin: str = "") -> Ran:
        monkeypatch.setattr("sys.stdin", io.StringIO(stdin))
        code = main(argv)
        written = capsys.readouterr()
        return Ran(code, written.out, written.err)

    return run


def test_uncertainty_grid_json_matches_the_library(fitted: Path, cli: Cli) -> None:
    ran = cli(["uncertainty", str(fitted), "--grid", "7x5", "--json"])
    assert ran.code == 0
    out = json.loads(ran.out)
    expected = uncertainty_grid(Profile.load(fitted), (7, 5))
    assert out["pixels"] == expected.pixels.reshape(-1, 2).tolist()
    np.testing.assert_allclose(out["sigma"], expected.sigma.ravel(), rtol=1e-12)


@pytest.fixture(scope="module")
def compared(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A ``--model all`` calibration of CAMERA: the chosen fit's profile and the full result."""
    result = calibrate(CAMERA.views(0.2, np.random.default_rng(4)), CAMERA.image_size, "all")
    assert isinstance(result, ModelComparison)
    folder = tmp_path_factory.mktemp("compared")
    result.best.to_profile().save(folder / "profile.json")
    (folder / "result.json").write_text(json.dumps(json_safe(result.to_dict())))
    return folder / "profile.json", folder / "result.json"


def test_uncertainty_shows_the_model_error_beside_the_noise(
    compared: tuple[Path, Path], fitted: Path, cli: Cli
) -> None:
    # Reference: the library's model error of the same comparison's candidates.
    profile_path, result_path = compared
    profile = Profile.load(profile_path)
    comparison = result_from_dict(json.loads(result_path.read_text()))
    expected = model_error(profile, candidate_profiles(profile, comparison))
    assert expected.measured
    ran = cli(
        ["uncertainty", str(profile_path), "--grid", "7x5", "--json", "--result", str(result_path)]
    )
    assert ran.code == 0
    out = json.loads(ran.out)
    assert out["model_error"] == json.loads(json.dumps(expected.to_dict()))
    assert f"model error: {expected.text()}" in ran.err and "noise only" in ran.err
    # stdin pixels carry it too; the human form prints it beside the rows
    ran = cli(["uncertainty", str(profile_path), "--result", str(result_path)], "[[320, 240]]")
    assert json.loads(ran.out)["model_error"]["max"] == pytest.approx(expected.max, rel=1e-12)
    ran = cli(["uncertainty", str(profile_path), "--result", str(result_path)], "320 240\n")
    assert ran.code == 0 and len(ran.out.splitlines()) == 1 and "model error: the " in ran.err
    # without the calibration's candidates: not measured, and it says how to measure it
    ran = cli(["uncertainty", str(fitted), "--grid", "4x4", "--json"])
    assert json.loads(ran.out)["model_error"]["text"] == "not measured (no candidate fits)"
    assert "model error: not measured (no candidate fits) (--result FILE" in ran.err
    # a single-model result has no candidates either
    single = result_path.with_name("single.json")
    single.write_text(json.dumps(json_safe(comparison.fits["r2r4"].to_dict())))  # type: ignore[union-attr]
    ran = cli(["uncertainty", str(fitted), "--grid", "4x4", "--result", str(single)])
    assert ran.code == 0 and "model error: not measured (no candidate fits)\n" in ran.err
    ran = cli(["uncertainty", str(fitted), "--grid", "4x4", "--result", str(fitted) + ".missing"])
    assert ran.code == 2 and "cannot read the result" in ran.err


def test_uncertainty_of_stdin_pixels_lines_and_json(fitted: Path, cli: Cli) -> None:
    expected = projection_uncertainty(Profile.load(fitted), [[10.0, 20.0], [320.0, 240.0]])
    ran = cli(["uncertainty", str(fitted)], "10 20\n320 240\n")
    assert ran.code == 0
    rows = [line.split() for line in ran.out.splitlines()]
    np.testing.assert_allclose([float(r[2]) for r in rows], expected, rtol=1e-5)
    ran = cli(["uncertainty", str(fitted)], "[[10, 20], [320, 240]]")
    assert ran.code == 0
    out = json.loads(ran.out)
    np.testing.assert_allclose(out["sigma"], expected, rtol=1e-12)
    # at twice the size the same pixel positions are other rays; the command passes --size on
    ran = cli(["uncertainty", str(fitted), "--size", "1280x960"], "640 480")
    assert ran.code == 0


def test_uncertainty_errors(fitted: Path, tmp_path: Path, cli: Cli) -> None:
    bare = tmp_path / "bare.json"
    Profile(CAMERA.intrinsics, LENS, CAMERA.image_size).save(bare)
    ran = cli(["uncertainty", str(bare), "--grid", "4x4"])
    assert ran.code == 2
    assert "no parameter covariance" in ran.err
    ran = cli(["uncertainty", str(fitted), "--grid", "1x4"])
    assert ran.code == 2
    assert "--grid" in ran.err
    ran = cli(["uncertainty", str(fitted)], "1 2 3\n")
    assert ran.code == 2
    assert "line 1" in ran.err


def test_verify_points_file_exit_codes(fitted: Path, tmp_path: Path, cli: Cli) -> None:
    views = CAMERA.views(0.2, np.random.default_rng(9))
    good = tmp_path / "good.json"
    _points(views[:4]).save(good)
    ran = cli(["verify", str(fitted), "--points", str(good), "--json"])
    assert ran.code == 0, ran.err
    out = json.loads(ran.out)
    assert out["verdict"] == "pass" and out["rule"] == "model" and out["rms"] < 0.5
    assert out["drift"]["dof"] == 2 * 4 * 54 - 6 * 4 - 2 * out["set_aside"]
    # two boards cannot tell a refocus from a moved board: the model rule says so (exit 4);
    # a fixed threshold decides anyway
    few = tmp_path / "few.json"
    _points(views[:2]).save(few)
    ran = cli(["verify", str(fitted), "--points", str(few)])
    assert ran.code == 4 and ran.out.startswith("verify: inconclusive by rule model")
    ran = cli(["verify", str(fitted), "--points", str(few), "--max-rms", "0.5"])
    assert ran.code == 0 and ran.out.startswith("verify: pass by rule max_rms")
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
    ran = cli(["verify", str(fitted), "--points", str(bad), "--max-rms", "0.3"])
    assert ran.code == 1 and ran.out.startswith("verify: fail")


def test_verify_images_and_argument_errors(fitted: Path, tmp_path: Path, cli: Cli) -> None:
    image = render_chessboards(CAMERA, (9, 6), 25.0, views=[2], supersample=1, blur_sigma=0.5)[0]
    path = tmp_path / "board.png"
    cv2.imwrite(str(path), image)
    argv = ["verify", str(fitted), str(path), "--pattern", "9x6", "--square", "25", "--json"]
    ran = cli(argv)
    assert ran.code == 4  # one board: too weak to tell under the model rule
    assert json.loads(ran.out)["verdict"] == "inconclusive"
    ran = cli([*argv, "--max-rms", "0.5"])
    assert ran.code == 0
    assert json.loads(ran.out)["verdict"] == "pass"
    ran = cli(["verify", str(fitted), str(path)])
    assert ran.code == 2
    assert "--pattern" in ran.err
    ran = cli([*argv[:-1], "--max-rms", "-1"])  # argv without --json
    assert ran.code == 2
    assert "max_rms_px" in ran.err


def test_diff_json_matches_the_library(fitted: Path, tmp_path: Path, cli: Cli) -> None:
    other = tmp_path / "other.json"
    a = Profile.load(fitted)
    Profile(
        a.intrinsics, make_model("r2r4", {"k1": -0.25, "k2": 0.1}), a.image_size, {}, a.covariance
    ).save(other)
    ran = cli(["diff", str(fitted), str(other), "--grid", "9x7", "--json"])
    assert ran.code == 0
    out = json.loads(ran.out)
    expected = projection_diff(a, Profile.load(other), grid=(9, 7))
    assert out["median"] == pytest.approx(expected.stats()["median"], rel=1e-12)
    assert {"median", "p95", "max", "difference", "pixels"} <= set(out)
    assert out["covered"]["max"] <= out["max"]
    ran = cli(["diff", str(fitted), str(tmp_path / "missing.json")])
    assert ran.code == 2
    assert "cannot read profile" in ran.err
    ran = cli(["diff", str(fitted), str(other), "--size", "0x3"])
    assert ran.code == 2


def test_uncertainty_grid_json_has_the_summary_http_gives(fitted: Path, cli: Cli) -> None:
    """The grid's JSON carries the coverage and the summary of GET /uncertainty; the
    reference summary is recomputed here from the library's grid with numpy."""
    out = json.loads(cli(["uncertainty", str(fitted), "--grid", "9x7", "--json"]).out)
    g = uncertainty_grid(Profile.load(fitted), (9, 7))
    covered = g.covered.ravel()
    assert out["covered"] == covered.tolist() and out["grid"] == [9, 7]
    sigma = g.sigma.ravel()
    assert out["median_covered"] == pytest.approx(float(np.median(sigma[covered])), rel=1e-12)
    assert out["max"] == pytest.approx(float(np.max(sigma)), rel=1e-12)


def test_diff_json_into_a_closed_pipe_ends_quietly(fitted: Path, tmp_path: Path) -> None:
    """``undistort diff --json | head -c 10``: the reader leaves early; the command ends as
    one killed by SIGPIPE would (141), without a traceback."""
    import subprocess
    import sys

    other = tmp_path / "other.json"
    from dataclasses import replace

    replace(Profile.load(fitted), model=make_model("r2r4", {"k1": -0.29, "k2": 0.1})).save(other)
    cmd = [
        sys.executable,
        "-m",
        "service.cli",
        "diff",
        str(fitted),
        str(other),
        "--json",
        "--grid",
        "200x150",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout is not None and proc.stderr is not None
    assert len(proc.stdout.read(10)) == 10
    proc.stdout.close()  # as head does once it has its bytes
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 141
    assert "Traceback" not in err and "BrokenPipe" not in err
