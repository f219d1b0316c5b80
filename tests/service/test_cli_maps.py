"""Tests of ``undistort maps``, ``undistort image`` and ``undistort points``.

References are the library calls the commands wrap (calib.maps.build_maps,
calib.points.undistort_points) on the same profile, so the tests check
the command layer: arguments, file formats, errors and exit codes.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from calib import Intrinsics, make_model, undistort_points, undistort_points_to_rays
from calib.maps import build_maps, undistort_image
from calib.profiles import Profile
from service.cli import main
from tests.support.lenses import covered_profile, field_angles, inside_hull, sentence_angles

K = Intrinsics(520.0, 0.0, 515.0, 322.3, 236.8)
LENS = make_model("piecewise", {"f1": 0.97, "d1": -0.09, "f2": 0.89}, r2=0.8)
SIZE = (640, 480)


@pytest.fixture
def profile(tmp_path: Path) -> Path:
    path = tmp_path / "profile.json"
    Profile(K, LENS, SIZE).save(path)
    return path


def run(argv: list[str], stdin: str = "", monkeypatch: pytest.MonkeyPatch | None = None) -> int:
    if monkeypatch is not None:
        monkeypatch.setattr("sys.stdin", io.StringIO(stdin))
    return main(argv)


# -- maps ---------------------------------------------------------------------------


@pytest.mark.parametrize("map_type", ["float32", "fixed16"])
@pytest.mark.parametrize("direction", ["undistort", "distort"])
def test_maps_writes_the_library_tables(
    profile: Path, tmp_path: Path, map_type: str, direction: str
) -> None:
    out = tmp_path / "maps.npz"
    argv = ["maps", str(profile), "--size", "640x480", "--alpha", "0.3", "--direction", direction]
    assert run([*argv, "--map-type", map_type, "--out", str(out)]) == 0
    ref = build_maps(K, LENS, SIZE, alpha=0.3, direction=direction, map_type=map_type)  # type: ignore[arg-type]
    with np.load(out) as npz:
        assert set(npz.files) == {"map1", "map2", "camera_matrix", "roi"}
        np.testing.assert_array_equal(npz["map1"], ref.map1)
        np.testing.assert_array_equal(npz["map2"], ref.map2)
        np.testing.assert_array_equal(npz["camera_matrix"], ref.camera_matrix)
        assert tuple(npz["roi"]) == ref.roi
        # Straight into cv2.remap.
        image = np.full((SIZE[1], SIZE[0]), 100, np.uint8)
        assert cv2.remap(image, npz["map1"], npz["map2"], cv2.INTER_LINEAR).shape == image.shape


def test_maps_defaults_to_the_profile_size_and_camera(profile: Path, tmp_path: Path) -> None:
    out = tmp_path / "maps.npz"
    assert run(["maps", str(profile), "--out", str(out)]) == 0
    with np.load(out) as npz:
        assert npz["map1"].shape == (SIZE[1], SIZE[0])
        np.testing.assert_array_equal(npz["camera_matrix"], K.K)


def test_maps_at_another_size_scales_the_intrinsics(profile: Path, tmp_path: Path) -> None:
    out = tmp_path / "maps.npz"
    assert run(["maps", str(profile), "--size", "320x240", "--out", str(out)]) == 0
    with np.load(out) as npz:
        assert npz["map1"].shape == (240, 320)
        # Pixel-centre origin: u -> (u + 0.5) / 2 - 0.5.
        np.testing.assert_allclose(npz["camera_matrix"][0, 2], (K.u0 + 0.5) / 2 - 0.5)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--size", "640"], "WIDTHxHEIGHT"),
        (["--size", "0x480"], "positive"),
        (["--alpha", "1.5"], "alpha"),
    ],
)
def test_maps_rejects_bad_arguments(
    profile: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], message: str
) -> None:
    out = tmp_path / "maps.npz"
    assert run(["maps", str(profile), *args, "--out", str(out)]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_maps_rejects_a_missing_or_corrupt_profile(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert run(["maps", str(tmp_path / "none.json"), "--out", str(tmp_path / "m.npz")]) == 2
    assert "cannot read profile" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    assert run(["maps", str(bad), "--out", str(tmp_path / "m.npz")]) == 2
    assert "not valid JSON" in capsys.readouterr().err


def test_maps_type_is_the_services_map_type(profile: Path, tmp_path: Path) -> None:
    # --map-type as the HTTP query parameter; --type, its first name, still works
    for option in ("--map-type", "--type"):
        out = tmp_path / f"maps{option}.npz"
        assert run(["maps", str(profile), option, "fixed16", "--out", str(out)]) == 0
        with np.load(out) as npz:
            assert npz["map1"].dtype == np.int16 and npz["map2"].dtype == np.uint16


@pytest.mark.parametrize("name", ["maps.npy", "maps", "maps.npz.tmp"])
def test_maps_out_must_be_an_npz(
    profile: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str
) -> None:
    # the file is an .npz archive: another name would mislead np.load's readers
    assert run(["maps", str(profile), "--out", str(tmp_path / name)]) == 2
    assert ".npz" in capsys.readouterr().err
    assert not (tmp_path / name).exists()


def test_maps_needs_out(profile: Path) -> None:
    with pytest.raises(SystemExit) as exc:
        run(["maps", str(profile)])
    assert exc.value.code != 0


# -- image --------------------------------------------------------------------------


@pytest.mark.parametrize("interpolation", ["nearest", "cubic", "lanczos4"])
def test_image_interpolation_by_opencv_name(
    profile: Path, tmp_path: Path, interpolation: str
) -> None:
    image = (np.random.default_rng(2).random((SIZE[1], SIZE[0])) * 250).astype(np.uint8)
    src, dst = tmp_path / "in.png", tmp_path / "out.png"
    cv2.imwrite(str(src), image)
    argv = ["image", str(profile), str(src), str(dst), "--interpolation", interpolation]
    assert run(argv) == 0
    flag = {"nearest": cv2.INTER_NEAREST, "cubic": cv2.INTER_CUBIC, "lanczos4": cv2.INTER_LANCZOS4}
    expected = undistort_image(image, K, LENS, interpolation=flag[interpolation])
    np.testing.assert_array_equal(cv2.imread(str(dst), cv2.IMREAD_UNCHANGED), expected)


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_image_corrects_like_the_library(profile: Path, tmp_path: Path, dtype: type) -> None:
    rng = np.random.default_rng(1)
    image: np.ndarray = (rng.random((SIZE[1], SIZE[0], 3)) * 250).astype(dtype)
    src, dst = tmp_path / "in.png", tmp_path / "out.png"
    cv2.imwrite(str(src), image)
    assert run(["image", str(profile), str(src), str(dst), "--alpha", "0"]) == 0
    out = cv2.imread(str(dst), cv2.IMREAD_UNCHANGED)
    assert out is not None
    t = build_maps(K, LENS, SIZE, alpha=0.0)
    np.testing.assert_array_equal(out, cv2.remap(image, t.map1, t.map2, cv2.INTER_LINEAR))
    assert out.dtype == dtype


def test_image_rejects_bad_files(
    profile: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    corrupt = tmp_path / "corrupt.jpg"
    corrupt.write_bytes(b"\xff\xd8 not a jpeg")
    assert run(["image", str(profile), str(corrupt), str(tmp_path / "o.png")]) == 2
    assert "cannot be decoded" in capsys.readouterr().err
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), np.zeros((10, 10), np.uint8))
    # another size is scaled; another aspect ratio too, with a warning naming both sizes
    assert run(["image", str(profile), str(small), str(tmp_path / "o.png")]) == 0
    err = capsys.readouterr().err
    assert "warning: 10x10 is not a uniform resize" in err and "640x480" in err
    good = tmp_path / "good.png"
    cv2.imwrite(str(good), np.zeros((SIZE[1], SIZE[0]), np.uint8))
    assert run(["image", str(profile), str(good), str(tmp_path / "o.nosuchformat")]) == 2
    assert "encode" in capsys.readouterr().err


# -- points -------------------------------------------------------------------------

PIXELS = [[100.0, 80.0], [320.0, 240.0], [600.5, 450.25]]


def test_points_lines_in_lines_out(
    profile: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    text = "# u v\n100 80\n320, 240\n\n600.5 450.25\n"
    assert run(["points", str(profile)], text, monkeypatch) == 0
    got = np.loadtxt(io.StringIO(capsys.readouterr().out))
    np.testing.assert_allclose(got, undistort_points(np.array(PIXELS), K, LENS, P=K.K), atol=1e-8)


@pytest.mark.parametrize("size", [None, (320, 240)])
def test_points_in_the_frame_of_maps_with_the_same_alpha(
    profile: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    size: tuple[int, int] | None,
) -> None:
    """`points --alpha 0` pixels are those of `maps --alpha 0`: the camera matrix it names
    is the maps' and the map at an undistorted point samples the raw point back."""
    extra = ["--size", f"{size[0]}x{size[1]}"] if size else []
    assert (
        run(["maps", str(profile), "--alpha", "0", "--out", str(tmp_path / "m.npz"), *extra]) == 0
    )
    capsys.readouterr()  # what maps said
    with np.load(tmp_path / "m.npz") as z:
        map1, map2, P = z["map1"], z["map2"], z["camera_matrix"]
    scale = 1.0 if size is None else size[0] / SIZE[0]
    raw = (np.array(PIXELS[:2]) * scale).tolist()
    assert run(["points", str(profile), "--alpha", "0", *extra], json.dumps(raw), monkeypatch) == 0
    captured = capsys.readouterr()
    named = json.loads(captured.err.split("camera matrix ", 1)[1].splitlines()[0])
    np.testing.assert_allclose(named, P, rtol=1e-12)
    for (u, v), (su, sv) in zip(json.loads(captured.out), raw, strict=True):
        iu, iv = round(u), round(v)  # the map at the nearest pixel: within about a pixel
        np.testing.assert_allclose([map1[iv, iu], map2[iv, iu]], [su, sv], atol=1.5)


def test_points_json_normalized(
    profile: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    assert run(["points", str(profile), "--normalized"], json.dumps(PIXELS), monkeypatch) == 0
    got = np.array(json.loads(capsys.readouterr().out))
    np.testing.assert_allclose(got, undistort_points(np.array(PIXELS), K, LENS), atol=1e-12)


def test_points_distort_is_the_inverse(
    profile: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    undistorted = undistort_points(np.array(PIXELS), K, LENS, P=K.K)
    assert (
        run(["points", str(profile), "--distort"], json.dumps(undistorted.tolist()), monkeypatch)
        == 0
    )
    got = np.array(json.loads(capsys.readouterr().out))
    np.testing.assert_allclose(got, PIXELS, atol=1e-8)


def test_points_beyond_the_valid_radius_are_null(
    profile: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    far = [[320.0, 240.0], [-20000.0, 240.0]]
    assert run(["points", str(profile), "--distort"], json.dumps(far), monkeypatch) == 0
    captured = capsys.readouterr()
    got = json.loads(captured.out)
    assert got[0] is not None and got[1] is None
    assert "1 of 2" in captured.err


@pytest.mark.parametrize(
    ("stdin", "message"),
    [
        ("", "no points"),
        ("1 2 3\n", "line 1"),
        ("1 x\n", "line 1"),
        ("[[1, 2], [3]]", "pairs"),
        ("[[1, 2]", "not valid JSON"),
        ("[[1, true]]", "pairs"),
        ("nan 1\n", "finite"),
    ],
)
def test_points_rejects_bad_input(
    profile: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    stdin: str,
    message: str,
) -> None:
    assert run(["points", str(profile)], stdin, monkeypatch) == 2
    assert message in capsys.readouterr().err


#: A fisheye profile whose image reaches about 120 degrees off axis at the corners.
K_FISHEYE = Intrinsics(200.0, 0.0, 200.0, 319.5, 239.5)
FISHEYE = make_model("kannala-brandt", {"k1": -0.02, "k2": 0.003, "k3": -0.0005, "k4": 0.00002})
#: The centre, a pixel 60 degrees off axis and a corner beyond 90 degrees.
WIDE_PIXELS = [[319.5, 239.5], [500.0, 239.5], [0.0, 0.0]]


@pytest.fixture
def fisheye_profile(tmp_path: Path) -> Path:
    path = tmp_path / "fisheye.json"
    Profile(K_FISHEYE, FISHEYE, SIZE).save(path)
    return path


def test_points_rays_cover_the_field_beyond_90_degrees(
    fisheye_profile: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    # The reference is the library call the command wraps (undistort_points_to_rays).
    text = "\n".join(f"{u} {v}" for u, v in WIDE_PIXELS)
    assert run(["points", str(fisheye_profile), "--rays"], text, monkeypatch) == 0
    captured = capsys.readouterr()
    got = np.loadtxt(io.StringIO(captured.out))
    want = undistort_points_to_rays(np.array(WIDE_PIXELS), K_FISHEYE, FISHEYE)
    np.testing.assert_allclose(got, want, atol=1e-11)
    assert got[2, 2] < 0  # the corner's ray points behind the image plane
    # an imported profile: nothing on stderr but that its covered field is not known
    assert captured.err == "undistort points: covered field: not known\n"
    # as pixels the corner has no undistorted point, and the command says why
    assert run(["points", str(fisheye_profile)], json.dumps(WIDE_PIXELS), monkeypatch) == 0
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    assert out[0] is not None and out[1] is not None and out[2] is None
    assert "1 of 3" in captured.err and "beyond 90 degrees" in captured.err
    assert "rays" in captured.err


@pytest.mark.parametrize("extra", [["--distort"], ["--normalized"], ["--alpha", "0"]])
def test_points_rays_refuse_other_output_options(
    fisheye_profile: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    extra: list[str],
) -> None:
    assert run(["points", str(fisheye_profile), "--rays", *extra], "1 2\n", monkeypatch) == 2
    assert "--rays" in capsys.readouterr().err


def test_points_and_maps_say_the_covered_field_on_stderr(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    # a simulated calibration's profile: the count outside its coverage hull against
    # cv2.pointPolygonTest of the stored polygon; stdout stays the points alone
    p = covered_profile()
    path = tmp_path / "covered.json"
    p.save(path)
    w, h = p.image_size
    u, v = np.meshgrid(np.linspace(0, w - 1, 7), np.linspace(0, h - 1, 9))
    pixels = np.column_stack([u.ravel(), v.ravel()])
    inside, clear = inside_hull(p, pixels)
    assert clear.all() and 0 < inside.sum() < len(pixels)
    text = "\n".join(f"{a} {b}" for a, b in pixels)
    assert run(["points", str(path)], text, monkeypatch) == 0
    out, err = capsys.readouterr()
    assert np.loadtxt(io.StringIO(out)).shape == pixels.shape
    assert f"{(~inside).sum()} of {len(pixels)} point(s) outside" in err
    line = next(x for x in err.splitlines() if "covered field:" in x)
    reached, at = sentence_angles(line)
    want_reached, want_at = field_angles(p)
    assert abs(reached - want_reached) <= 0.15 and abs(at - want_at) <= 0.051
    assert run(["maps", str(path), "--out", str(tmp_path / "m.npz")]) == 0
    out, err = capsys.readouterr()
    assert "covered field: calibration corners reached" in err and "covered" not in out


def test_points_of_a_profile_without_coverage_say_not_known(
    profile: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    assert run(["points", str(profile)], "100 80\n", monkeypatch) == 0
    err = capsys.readouterr().err
    assert "undistort points: covered field: not known\n" in err and "outside" not in err


def test_image_of_another_size_is_corrected_with_the_scaled_profile(
    profile: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A 1280x960 image of the 640x480 camera: corrected with the intrinsics scaled to it, the
    reference built here from the hand-scaled matrix ((u0 + 0.5) s - 0.5); a --size other
    than the image's is refused, another aspect ratio warned about."""
    image = (np.random.default_rng(3).random((960, 1280)) * 250).astype(np.uint8)
    src, dst = tmp_path / "big.png", tmp_path / "out.png"
    cv2.imwrite(str(src), image)
    assert run(["image", str(profile), str(src), str(dst), "--size", "1280x960"]) == 0
    assert "scaled" in capsys.readouterr().err
    scaled = Intrinsics(2 * K.alpha, 0.0, 2 * K.beta, 2 * K.u0 + 0.5, 2 * K.v0 + 0.5)
    t = build_maps(scaled, LENS, (1280, 960))
    want = cv2.remap(image, t.map1, t.map2, cv2.INTER_LINEAR)
    np.testing.assert_array_equal(cv2.imread(str(dst), cv2.IMREAD_UNCHANGED), want)
    assert run(["image", str(profile), str(src), str(dst), "--size", "640x480"]) == 2
    assert "1280x960" in capsys.readouterr().err
    wide = tmp_path / "wide.png"
    cv2.imwrite(str(wide), np.zeros((360, 640), np.uint8))
    assert run(["image", str(profile), str(wide), str(dst)]) == 0  # corrected, with a warning
    assert "warning: 640x360 is not a uniform resize" in capsys.readouterr().err
