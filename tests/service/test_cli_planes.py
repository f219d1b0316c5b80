"""Tests of ``undistort plane`` and the ``--plane`` forms of ``maps``, ``image`` and ``points``.

References are the library calls the commands wrap (calib.planes on the same profile and
view) and the simulator's truth (tests/support/planes.py: a camera over a conveyor, a
3 mm board on it), so the tests check the command layer: arguments, files, output,
errors and exit codes.
"""

from __future__ import annotations

import io
import json
from functools import cache
from pathlib import Path

import cv2
import numpy as np
import pytest

from calib.planes import Plane, estimate_plane, metric_maps, pixels_to_plane
from calib.profiles import Profile
from calib.targets.pointsfile import points_file
from service.cli import main
from tests.support import planes as sim

REGION = "--region=-40,-40,240,165"


@cache
def _profile() -> Profile:
    return sim.calibrated(0.2, np.random.default_rng(5)).to_profile()


@cache
def _image() -> np.ndarray:
    return sim.plane_image(np.random.default_rng(6))


@pytest.fixture
def files(tmp_path: Path) -> dict[str, Path]:
    paths = {
        "profile": tmp_path / "profile.json",
        "image": tmp_path / "plane.png",
        "points": tmp_path / "view.json",
        "plane": tmp_path / "plane.json",
    }
    _profile().save(paths["profile"])
    cv2.imwrite(str(paths["image"]), _image())
    view = points_file(
        sim.camera().image_size, sim.TARGET.object_points(), [("plane", sim.board_pixels())]
    )
    view.save(paths["points"])
    return paths


def run(argv: list[str], monkeypatch: pytest.MonkeyPatch | None = None, stdin: str = "") -> int:
    if monkeypatch is not None:
        monkeypatch.setattr("sys.stdin", io.StringIO(stdin))
    return main([str(a) for a in argv])


def _plane(files: dict[str, Path]) -> Plane:
    args = ["plane", files["profile"], files["image"], "--pattern", "9x6", "--square", "25"]
    assert run([*args, "--thickness", "3", "--out", files["plane"]]) == 0
    return Plane.from_json(files["plane"].read_bytes())


def test_plane_from_an_image_is_the_librarys(
    files: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    plane = _plane(files)
    out = capsys.readouterr().out
    detection = sim.TARGET.detect(_image())
    ref = estimate_plane(
        _profile(), sim.TARGET.object_points_of(detection), detection.corners, thickness=3.0
    )
    np.testing.assert_allclose(plane.tvec, ref.tvec, rtol=1e-12)
    np.testing.assert_allclose(plane.covariance, ref.covariance, rtol=1e-9)
    assert plane.thickness == 3.0 and plane.ambiguity is None
    assert f"RMS {ref.rms_px:.4g} px" in out
    assert "mm per pixel at the image centre: 0.79" in out  # ~ 388 mm / 560 px / cos(24 deg)
    assert f"distance {ref.distance_mm:.4g} mm" in out


def test_plane_from_a_points_file(
    files: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    args = ["plane", files["profile"], "--points", files["points"], "--out", files["plane"]]
    assert run([*args, "--thickness", str(sim.THICKNESS_MM)]) == 0
    plane = Plane.from_json(files["plane"].read_bytes())
    # the exact pixels of the board's face: the conveyor, to the profile's error
    assert np.linalg.norm(plane.tvec - sim.scene().tvec) < 2.0
    assert "RMS" in capsys.readouterr().out


def test_plane_names_a_symmetric_target(
    files: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    args = ["plane", files["profile"], "--points", files["points"], "--out", files["plane"]]
    assert run([*args, "--pattern", "8x6", "--square", "25"]) == 0
    captured = capsys.readouterr()
    assert "ambiguous orientation" in captured.out and "180 deg" in captured.err
    assert Plane.from_json(files["plane"].read_bytes()).ambiguity is not None


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--pattern", "8x6", "--square", "25"], "no chessboard 8x6 found"),
        (["--pattern", "9x6"], "need --pattern COLSxROWS and --square SIZE"),
        (["--pattern", "9x6", "--square", "25", "--thickness", "-1"], "thickness"),
        (["--pattern", "9x6", "--square", "25", "--max-rms", "0.001"], "over the limit"),
    ],
)
def test_plane_refuses_with_exit_2(
    files: dict[str, Path], capsys: pytest.CaptureFixture[str], extra: list[str], message: str
) -> None:
    assert run(["plane", files["profile"], files["image"], *extra, "--out", files["plane"]]) == 2
    assert message in capsys.readouterr().err
    assert not files["plane"].exists()


def test_plane_refuses_too_few_points_and_many_views(
    files: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    few = tmp_path / "few.json"
    obj = sim.TARGET.object_points()
    points_file(sim.camera().image_size, obj, [("a", sim.board_pixels()[:4], range(4))]).save(few)
    assert run(["plane", files["profile"], "--points", few, "--out", files["plane"]]) == 2
    assert "at least 6 points" in capsys.readouterr().err
    two = tmp_path / "two.json"
    px = sim.board_pixels()
    points_file(sim.camera().image_size, obj, [("a", px), ("b", px + 1)]).save(two)
    assert run(["plane", files["profile"], "--points", two, "--out", files["plane"]]) == 2
    assert "one view" in capsys.readouterr().err
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), _image()[::2, ::2])
    argv = ["plane", files["profile"], small, "--pattern", "9x6", "--square", "25"]
    assert run([*argv, "--out", files["plane"]]) == 2
    assert "320x240 but the profile is of 640x480" in capsys.readouterr().err
    assert not files["plane"].exists()


def test_points_to_mm_and_back(
    files: dict[str, Path], monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    plane = _plane(files)
    capsys.readouterr()
    pixels = sim.conveyor_pixels()[:5]
    lines = "\n".join(f"{u} {v}" for u, v in pixels)
    assert run(["points", files["profile"], "--plane", files["plane"]], monkeypatch, lines) == 0
    got = np.loadtxt(io.StringIO(capsys.readouterr().out))
    ref = pixels_to_plane(_profile(), plane, pixels, sources=())
    np.testing.assert_allclose(got, ref.points, rtol=1e-10)
    back = "\n".join(f"{x} {y}" for x, y in got)
    argv = ["points", files["profile"], "--plane", files["plane"], "--distort"]
    assert run(argv, monkeypatch, back) == 0
    np.testing.assert_allclose(np.loadtxt(io.StringIO(capsys.readouterr().out)), pixels, atol=1e-6)


def test_points_json_adds_sigma(
    files: dict[str, Path], monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    plane = _plane(files)
    capsys.readouterr()
    argv = ["points", files["profile"], "--plane", files["plane"], "--json"]
    assert run(argv, monkeypatch, "320 240\n100 100\n") == 0
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    ref = pixels_to_plane(_profile(), plane, [[320.0, 240.0], [100.0, 100.0]])
    assert ref.sigma is not None
    np.testing.assert_allclose(doc["sigma"], ref.sigma, rtol=1e-9)
    assert doc["units"] == "mm" and doc["sigma_covers"] == ["profile", "pose"]
    assert "does not cover" in captured.err
    assert run([*argv, "--pixel-sigma", "0.5"], monkeypatch, "320 240\n") == 0
    wider = json.loads(capsys.readouterr().out)["sigma"][0]
    assert all(w > s for w, s in zip(wider, doc["sigma"][0], strict=True))


def test_points_json_needs_a_profile_covariance(
    files: dict[str, Path],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    _plane(files)
    bare = tmp_path / "bare.json"
    p = _profile()
    Profile(p.intrinsics, p.model, p.image_size).save(bare)  # as an OpenCV YAML import
    argv = ["points", bare, "--plane", files["plane"], "--json"]
    assert run(argv, monkeypatch, "320 240\n") == 2
    assert "recalibrate" in capsys.readouterr().err
    assert run(argv[:-1], monkeypatch, "320 240\n") == 0  # the mm alone need none


def test_points_json_needs_plane(
    files: dict[str, Path], monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    assert run(["points", files["profile"], "--json"], monkeypatch, "1 2\n") == 2
    assert "need --plane" in capsys.readouterr().err


@pytest.mark.parametrize("map_type", ["float32", "fixed16"])
def test_maps_with_a_plane_writes_the_metric_tables(
    files: dict[str, Path], capsys: pytest.CaptureFixture[str], map_type: str
) -> None:
    plane = _plane(files)
    out = files["plane"].with_name("metric.npz")
    argv = ["maps", files["profile"], "--plane", files["plane"], "--mm-per-pixel", "0.5", REGION]
    assert run([*argv, "--map-type", map_type, "--out", out]) == 0
    ref = metric_maps(_profile(), plane, 0.5, (-40, -40, 240, 165), map_type)  # type: ignore[arg-type]
    with np.load(out) as npz:
        np.testing.assert_array_equal(npz["map1"], ref.map1)
        np.testing.assert_array_equal(npz["map2"], ref.map2)
        np.testing.assert_array_equal(npz["camera_matrix"], ref.camera_matrix)
        assert tuple(npz["roi"]) == ref.roi
    assert "560x410 metric tables" in capsys.readouterr().out


def test_image_with_a_plane_is_the_top_view(files: dict[str, Path]) -> None:
    plane = _plane(files)
    out = files["plane"].with_name("top.png")
    argv = ["image", files["profile"], files["image"], out, "--plane", files["plane"]]
    assert run([*argv, "--mm-per-pixel", "0.25", REGION]) == 0
    top = cv2.imread(str(out), cv2.IMREAD_GRAYSCALE)
    assert top.shape == (820, 1120)
    found, corners = cv2.findChessboardCornersSB(top, sim.PATTERN, cv2.CALIB_CB_ACCURACY)
    assert found
    steps = np.linalg.norm(np.diff(corners.reshape(6, 9, 2), axis=1), axis=-1)
    # The board's face is 3 mm above the plane: seen from the camera centre, a plane
    # parallel to the conveyor is magnified onto it by the ratio of their distances.
    magnified = plane.distance_mm / (plane.distance_mm - 3.0)
    assert np.mean(steps) == pytest.approx(100.0 * magnified, rel=2e-3)


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--mm-per-pixel", "0", REGION], "mm_per_pixel must be a finite number > 0"),
        (["--mm-per-pixel", "-1", REGION], "mm_per_pixel must be a finite number > 0"),
        (["--mm-per-pixel", "0.5", "--region", "240,165,-40,-40"], "X1 > X0"),
        (["--mm-per-pixel", "0.5", "--region", "1,2,3"], "four numbers"),
        (["--mm-per-pixel", "0.001", REGION], "over the limit of 33554432 pixels"),
        ([REGION], "--plane needs --mm-per-pixel"),
        (["--mm-per-pixel", "0.5", REGION, "--alpha", "0"], "--alpha do not apply"),
    ],
)
def test_maps_with_a_plane_refuses_with_exit_2(
    files: dict[str, Path], capsys: pytest.CaptureFixture[str], extra: list[str], message: str
) -> None:
    _plane(files)
    out = files["plane"].with_name("metric.npz")
    assert run(["maps", files["profile"], "--plane", files["plane"], *extra, "--out", out]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_metric_options_need_a_plane(
    files: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    out = files["plane"].with_name("m.npz")
    assert run(["maps", files["profile"], "--mm-per-pixel", "1", "--out", out]) == 2
    assert "need --plane" in capsys.readouterr().err


def test_a_plane_of_another_camera_is_refused(
    files: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _plane(files)
    other = tmp_path / "other.json"
    p = _profile()
    Profile(p.intrinsics_for(1280, 960), p.model, (1280, 960), covariance=None).save(other)
    out = tmp_path / "m.npz"
    argv = ["maps", other, "--plane", files["plane"], "--mm-per-pixel", "1", REGION, "--out", out]
    assert run(argv) == 2
    assert "a plane belongs to the camera" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "undistort-plane", "format_version": 1}')
    argv = ["maps", files["profile"], "--plane", bad, "--mm-per-pixel", "1", REGION, "--out", out]
    assert run(argv) == 2
    assert "plane is missing" in capsys.readouterr().err


def test_report_draws_each_plane_given(
    files: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    plane = _plane(files)
    second = tmp_path / "belt2.json"
    second.write_text(files["plane"].read_text())
    page = tmp_path / "report.html"
    base = ["report", str(files["profile"]), "-o", str(page)]
    assert run([*base, "--plane", str(files["plane"]), "--plane", str(second)]) == 0
    html = page.read_text()
    assert 'id="plane-plane"' in html and 'id="plane-belt2"' in html
    # the extent: the board's object points (here, computed from the target)
    obj = sim.TARGET.object_points()
    lo, hi = obj[:, :2].min(axis=0), obj[:, :2].max(axis=0)
    assert f"X {lo[0]:.4g} to {hi[0]:.4g} mm, Y {lo[1]:.4g} to {hi[1]:.4g} mm" in html
    assert f"the view&#39;s RMS {plane.rms_px:.3g} px" in html
    # a plane of another camera size: exit 2 naming it, no page written
    doc = json.loads(files["plane"].read_text())
    other = tmp_path / "wide.json"
    other.write_text(json.dumps({**doc, "image_size": [800, 600]}))
    capsys.readouterr()
    page.unlink()
    assert run([*base, "--plane", str(other)]) == 2
    assert "800x600" in capsys.readouterr().err and not page.exists()
    assert run([*base, "--plane", str(files["plane"]), "--plane", str(files["plane"])]) == 2
    assert "same name" in capsys.readouterr().err
