"""``undistort calibrate`` and ``undistort simulate`` end to end (synthetic data)."""

from __future__ import annotations

import io
import json

import cv2
import numpy as np
import pytest

from calib.models import make_model
from calib.profiles import Profile
from calib.simulate import chessboard_camera, render_chessboards, virtual_camera
from calib.targets.pointsfile import points_file
from service.cli import main
from tests.support.lenses import wide_views


@pytest.fixture(scope="module")
def board_images(tmp_path_factory) -> list[str]:
    folder = tmp_path_factory.mktemp("boards")
    cam = chessboard_camera(make_model("r2r4", {"k1": -0.12, "k2": 0.03}), views=4)
    paths = []
    for i, image in enumerate(render_chessboards(cam, (9, 6), 25.0, blur_sigma=0.5)):
        path = folder / f"board{i}.png"
        cv2.imwrite(str(path), image)
        paths.append(str(path))
    blank = folder / "blank.png"
    cv2.imwrite(str(blank), np.full((480, 640), 200, np.uint8))
    return [*paths, str(blank)]


@pytest.fixture(scope="module")
def points_path(tmp_path_factory) -> str:
    cam = virtual_camera(1)
    views = cam.views(0.5, np.random.default_rng(0))
    path = tmp_path_factory.mktemp("points") / "camera1.json"
    points_file(cam.image_size, cam.object_points, [(v.name, v.image_points) for v in views]).save(
        path
    )
    return str(path)


def test_calibrate_images_writes_profile(board_images, tmp_path, capsys) -> None:
    out = tmp_path / "profile.json"
    code = main(
        [
            "calibrate",
            *board_images,
            "--pattern",
            "9x6",
            "--square",
            "25",
            "--model",
            "r2r4",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    captured = capsys.readouterr()
    assert "blank.png: skipped" in captured.err
    assert "%" in captured.err  # the progress bar
    assert "r2r4" in captured.out and "per-view RMS" in captured.out
    profile = Profile.load(out)
    assert profile.model.id == "r2r4"
    assert profile.image_size == (640, 480)
    assert profile.intrinsics.alpha == pytest.approx(560.0, rel=2e-3)
    assert profile.quality["rms"] < 0.1


def test_calibrate_all_json(points_path, tmp_path, capsys) -> None:
    out = tmp_path / "auto.json"
    code = main(
        ["calibrate", "--points", points_path, "--model", "all", "--json", "--out", str(out)]
    )
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
    assert set(doc) == {"fits", "selection", "verdict"}
    assert doc["verdict"]["fit"] == doc["selection"]["auto"]
    assert doc["verdict"]["status"] in ("pass", "warn")
    assert set(doc["fits"]) == {
        "r2r4",
        "r1r2",
        "piecewise",
        "piecewise-3",
        "piecewise-4",
        "opencv5",
        "piecewise-theta",
        "kannala-brandt",
    }
    for key, fit in doc["fits"].items():
        for field in (
            *("model", "params", "intrinsics", "J", "rms", "N", "p", "gaic", "gmdl"),
            *("rms_all", "n_outliers", "outliers", "verdict", "residuals", "outlier"),
        ):
            assert field in fit, (key, field)
        assert fit["n_outliers"] == len(fit["outliers"]) == sum(fit["outlier"])
        assert set(fit["intrinsics"]) == {"alpha", "gamma", "beta", "u0", "v0"}
        if fit["model"] == "piecewise":
            assert fit["r2"] > 0
    sel = doc["selection"]
    assert sel["reference"] == "r2r4"
    assert sel["gaic"] in doc["fits"] and sel["gmdl"] in doc["fits"]
    ref = doc["fits"]["r2r4"]
    assert ref["N"] == 256 * 5 - ref["n_outliers"]  # one outlier set for every fit
    assert sel["eps2"] == pytest.approx(ref["J"] / (ref["N"] - 2))
    # --out with "all" holds the auto choice (GAIC winner with a closed-form inverse)
    profile = Profile.load(out)
    assert profile.quality["fit"] == sel["auto"]


def test_calibrate_single_model_json(points_path, capsys) -> None:
    assert (
        main(
            [
                "calibrate",
                "--points",
                points_path,
                "--model",
                "piecewise",
                "--segments",
                "3",
                "--json",
            ]
        )
        == 0
    )
    doc = json.loads(capsys.readouterr().out)
    assert doc["model"] == "piecewise" and doc["options"]["segments"] == 3
    assert len(doc["params"]) == 4 and doc["N"] == 1280


def test_calibrate_wide_angle_points_picks_an_angular_model(tmp_path, capsys) -> None:
    # The simulator's 160 degree OpenCV fisheye camera (calib.simulate.wide_angle_camera).
    cam, views = wide_views(160.0, seed=3)
    path = tmp_path / "wide.json"
    points_file(cam.image_size, cam.object_points, [(v.name, v.image_points) for v in views]).save(
        path
    )
    out = tmp_path / "wide-profile.json"
    assert main(["calibrate", "--points", str(path), "--model", "auto", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "auto choice (closed-form inverse): piecewise-theta (wide lens" in text
    assert "kannala-brandt" in text and "theta2=" in text
    profile = Profile.load(out)
    assert profile.model.id == "piecewise-theta"
    assert profile.intrinsics.alpha == pytest.approx(cam.intrinsics.alpha, rel=0.01)


def test_missing_image_fails_naming_it(board_images, capsys) -> None:
    code = main(
        ["calibrate", board_images[0], "/nonexistent/x.png", "--pattern", "9x6", "--square", "25"]
    )
    assert code == 2
    assert "/nonexistent/x.png" in capsys.readouterr().err


def test_too_few_boards_fails(board_images, capsys) -> None:
    code = main(
        ["calibrate", board_images[0], board_images[-1], "--pattern", "9x6", "--square", "25"]
    )
    assert code == 2
    err = capsys.readouterr().err
    assert "at least 3" in err and "blank.png" in err


def test_images_need_pattern_and_square(board_images, capsys) -> None:
    assert main(["calibrate", *board_images[:3]]) == 2
    assert "--pattern" in capsys.readouterr().err


def test_bad_points_file_fails(tmp_path, capsys) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text('{"image_size": [640, 480]}')
    assert main(["calibrate", "--points", str(bad)]) == 2
    assert "bad.json" in capsys.readouterr().err


def test_simulate_table_and_json(capsys) -> None:
    assert main(["simulate", "--camera", "2", "--trials", "2"]) == 0
    out = capsys.readouterr().out
    assert "camera 2" in out and "| piecewise |" in out
    assert main(["simulate", "--camera", "1", "--trials", "2", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["trials"] == 2 and doc["noise"] == 0.5
    assert set(doc["fits"]) >= {"r2r4", "piecewise"}


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_bar_redraws_in_place_on_a_terminal_only() -> None:
    # the bar asks the stream it writes to whether it is a terminal (it once asked
    # its constructor argument, None by default, and so never redrew in place)
    from service.cli.calibrate import ProgressBar

    term = _Terminal()
    bar = ProgressBar(term)
    for k in range(5):
        bar(f"view {k}", k / 4)
    bar.close()
    drawn = term.getvalue()
    assert "\r" in drawn and drawn.count("\n") <= 1 and "100%" in drawn and "view 4" in drawn
    log = io.StringIO()
    bar = ProgressBar(log)
    for k in range(5):
        bar(f"view {k}", k / 4)
    bar.close()
    lines = log.getvalue().splitlines()
    assert "\r" not in log.getvalue() and len(lines) == 5 and lines[-1].endswith("100% view 4")


@pytest.fixture(scope="module")
def circle_images(tmp_path_factory) -> list[str]:
    """Four views of an asymmetric circle grid (OpenCV's 4x11, spacing 20) through r1r2."""
    from calib.simulate import render_targets, target_camera
    from calib.targets import make_target

    folder = tmp_path_factory.mktemp("circles")
    grid = make_target("acircles", "4x11", 20.0)
    cam = target_camera(make_model("r1r2", {"k1": -0.06, "k2": -0.12}), grid, focal=520.0, views=4)
    paths = []
    for i, image in enumerate(render_targets(cam, grid, blur_sigma=0.5)):
        path = folder / f"grid{i}.png"
        cv2.imwrite(str(path), image)
        paths.append(str(path))
    return paths


def test_calibrate_circle_grid_images(circle_images, tmp_path, capsys) -> None:
    out = tmp_path / "grid.json"
    args = ["calibrate", *circle_images, "--target", "acircles", "--pattern", "4x11"]
    code = main([*args, "--square", "20", "--model", "r1r2", "--out", str(out)])
    assert code == 0, capsys.readouterr().err
    profile = Profile.load(out)
    # The truth: fx = 520 px (the grid's virtual camera); a fraction of a percent.
    assert profile.intrinsics.alpha == pytest.approx(520.0, rel=3e-3)


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--target", "charuco", "--marker", "15", "--dictionary", "DICT_1X1_1"], "unknown ArUco"),
        (["--target", "charuco", "--marker", "30", "--dictionary", "DICT_5X5_100"], "smaller"),
        (["--target", "circles", "--dictionary", "DICT_5X5_100"], "only apply to a charuco"),
        (["--target", "acircles", "--legacy"], "legacy only apply to a charuco"),
        (
            ["--target", "charuco", "--marker", "15", "--dictionary", "DICT_5X5_100"],
            "charuco 4x11 found, got 0 of 4",
        ),
    ],
)
def test_calibrate_refuses_bad_targets(circle_images, tmp_path, capsys, extra, message) -> None:
    out = tmp_path / "never.json"
    args = ["calibrate", *circle_images, "--pattern", "4x11", "--square", "20", *extra]
    assert main([*args, "--out", str(out)]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_the_same_image_given_twice_is_refused_naming_it(board_images, capsys, monkeypatch) -> None:
    """One file under two spellings is one file: refused before any detection, as the
    service refuses repeated names (independent: the set of resolved paths)."""
    first = board_images[0]
    folder, name = first.rsplit("/", 1)
    monkeypatch.chdir(folder)
    argv = ["calibrate", first, f"./{name}", name, board_images[1], "--pattern", "9x6"]
    assert main([*argv, "--square", "25"]) == 2
    err = capsys.readouterr().err
    assert "given once" in err and "3 times" in err and "board0.png" in err
    assert "board1.png" not in err
