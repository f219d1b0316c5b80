"""``undistort maps``, ``undistort image`` and ``undistort points``.

``maps`` writes the ``cv2.remap`` tables of a profile as an ``.npz`` (the same
file ``GET /cameras/{id}/maps`` serves: ``map1``, ``map2`` (empty for none),
``camera_matrix`` and ``roi``); ``image`` corrects one image file;
``points`` reads points on stdin ("u v" lines or a JSON array of pairs) and
writes them corrected (or, with ``--distort``, distorted) in the same form.
Like the service, ``--alpha`` is optional (without it the corrected image
keeps the profile's camera matrix) and ``--size`` other than the profile's
scales the intrinsics to that size.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from calib.camera import FloatArray, Intrinsics
from calib.errors import InvalidInputError
from calib.maps import (
    INTERPOLATIONS,
    MAP_TYPES,
    build_maps,
    distort_image,
    optimal_new_camera,
    undistort_image,
)
from calib.opencv_errors import describe
from calib.points import (
    distort_points,
    invalid_points_message,
    undistort_points,
    undistort_points_to_rays,
)
from calib.profiles import Profile, load_profile
from calib.targets.images import load_raw_image
from service.cli.common import add_command, parse_size
from service.cli.planes import (
    add_plane_arguments,
    no_metric_options,
    run_plane_image,
    run_plane_maps,
    run_plane_points,
)
from service.maps_service import npz_bytes

#: The table types the command offers (float32x2 is a library-only layout).
CLI_MAP_TYPES = tuple(t for t in MAP_TYPES if t != "float32x2")


def register(subparsers: Any) -> None:
    m = add_command(subparsers, "maps", run_maps)
    m.add_argument("profile", help="profile JSON")
    m.add_argument("--size", help="table size WIDTHxHEIGHT (default: the profile's image size)")
    _alpha_argument(m)
    m.add_argument(
        "--direction",
        choices=("undistort", "distort"),
        default="undistort",
        help="undistort: corrected pixel -> raw pixel; distort: raw pixel -> ideal pixel",
    )
    m.add_argument(
        "--map-type",
        "--type",
        dest="map_type",
        choices=CLI_MAP_TYPES,
        default="float32",
        help="table type, as the service's map_type (default float32)",
    )
    m.add_argument(
        "--out", required=True, metavar="MAPS.npz", help="output file (a numpy .npz archive)"
    )
    add_plane_arguments(m, metric=True)

    i = add_command(subparsers, "image", run_image)
    i.add_argument("profile", help="profile JSON")
    i.add_argument("input", metavar="IN", help="image file (8- or 16-bit, any channels)")
    i.add_argument(
        "output", metavar="OUT", help="output image file; the extension picks the format"
    )
    i.add_argument(
        "--size",
        help="WIDTHxHEIGHT the image must have (default: its own; another size than the "
        "profile's scales the intrinsics, as maps --size)",
    )
    _alpha_argument(i)
    i.add_argument(
        "--interpolation",
        choices=list(INTERPOLATIONS),
        default="linear",
        help="cv2.INTER_* by name (default linear)",
    )
    i.add_argument(
        "--distort", action="store_true", help="render the raw view of an ideal image instead"
    )
    add_plane_arguments(i, metric=True)

    p = add_command(subparsers, "points", run_points)
    p.add_argument("profile", help="profile JSON")
    p.add_argument(
        "--size", help="WIDTHxHEIGHT of the image the points are in (default: the profile's)"
    )
    _alpha_argument(p)
    p.add_argument(
        "--normalized",
        action="store_true",
        help="undistorted points in normalized coordinates instead of pixels",
    )
    p.add_argument(
        "--distort",
        action="store_true",
        help="the other direction: undistorted points in, distorted pixels out",
    )
    add_plane_arguments(p, metric=False)
    p.add_argument(
        "--json",
        action="store_true",
        help='with --plane: print {"points", "sigma"} (each point\'s 1 sigma in mm, or px)',
    )
    p.add_argument(
        "--pixel-sigma",
        type=float,
        metavar="PX",
        help="with --plane --json: the noise of your pixels, added to the sigma",
    )
    p.add_argument(
        "--rays",
        action="store_true",
        help=(
            "unit camera-frame rays out, 'X Y Z' lines (JSON: triples): every ray the lens "
            "sees, also at or beyond 90 degrees from the axis (wide-angle lenses), which "
            "have no undistorted pixel"
        ),
    )


def _alpha_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--alpha",
        type=float,
        help=(
            "free scaling in [0, 1] as in cv2.getOptimalNewCameraMatrix: 0 every output "
            "pixel valid, 1 every source pixel kept (without --alpha: the profile's camera "
            "matrix)"
        ),
    )


# -- maps ----------------------------------------------------------------------------


def run_maps(args: argparse.Namespace) -> int:
    """Write cv2.remap look-up tables of a profile as .npz.

    Build the cv2.remap tables of a calibration profile and write them as an .npz with map1,
    map2, camera_matrix (the new one) and roi (x, y, w, h). With --plane, --mm-per-pixel and
    --region: metric tables, a top view of that rectangle of the plane (camera_matrix is then
    the output pixel -> plane mm matrix).
    """
    if Path(args.out).suffix.lower() != ".npz":
        raise InvalidInputError(
            f"--out {args.out!r}: the tables are written as a numpy .npz archive "
            "(map1, map2, camera_matrix, roi); give a file name ending in .npz"
        )
    if args.plane:
        _write(args.out, run_plane_maps(args))
        return 0
    no_metric_options(args)
    profile = load_profile(args.profile)
    width, height = parse_size(args.size) if args.size else profile.image_size
    tables = build_maps(
        scaled_intrinsics(profile, (width, height)),
        profile.model,
        (width, height),
        alpha=args.alpha,
        direction=args.direction,
        map_type=args.map_type,
    )
    _write(args.out, npz_bytes(tables))
    x, y, w, h = tables.roi
    print(
        f"{args.out}: {width}x{height} {args.direction} tables ({args.map_type}), "
        f"roi x={x} y={y} w={w} h={h}, {100 * tables.valid.mean():.2f}% valid"
    )
    _print_field("undistort maps", profile.covered_field().sentence)
    return 0


def _print_field(command: str, sentence: str | None, outside: str = "") -> None:
    """The field the profile is trusted over (:meth:`Profile.covered_field`) on stderr."""
    print(f"{command}: covered field: {sentence or 'not known'}{outside}", file=sys.stderr)


def _write(path: str, data: bytes) -> None:
    try:
        Path(path).write_bytes(data)
    except OSError as exc:
        raise InvalidInputError(f"cannot write {path!r}: {exc.strerror}") from exc


# -- image ---------------------------------------------------------------------------


def scaled_intrinsics(profile: Profile, size: tuple[int, int]) -> Intrinsics:
    """The profile's intrinsics at ``size``; a warning on stderr when it is not a uniform
    resize of the profile's (:meth:`calib.profiles.Profile.resize_warning`)."""
    warning = profile.resize_warning(*size)
    if warning is not None:
        print(f"undistort: warning: {warning}", file=sys.stderr)
    return profile.intrinsics_for(*size)


def run_image(args: argparse.Namespace) -> int:
    """Correct an image file.

    Undistort (or, with --distort, distort) one image through cv2.remap; with --plane,
    --mm-per-pixel and --region write the top view of that rectangle of the plane."""
    profile = load_profile(args.profile)
    image = load_raw_image(args.input)
    h, w = image.shape[:2]
    if args.size is not None and parse_size(args.size) != (w, h):
        raise InvalidInputError(f"--size {args.size} but image {args.input!r} is {w}x{h}")
    if args.plane:
        out = run_plane_image(args, profile, image, INTERPOLATIONS[args.interpolation])
    else:
        no_metric_options(args)
        out = _corrected(args, profile, image)
    ext = Path(args.output).suffix or ".png"
    try:
        ok, encoded = cv2.imencode(ext, out)
    except cv2.error as exc:
        raise InvalidInputError(f"cannot encode {args.output!r} as {ext}: {describe(exc)}") from exc
    if not ok:
        raise InvalidInputError(f"cannot encode {args.output!r} as {ext}")
    _write(args.output, encoded.tobytes())
    return 0


def _corrected(args: argparse.Namespace, profile: Profile, image: np.ndarray) -> np.ndarray:
    """The image undistorted (or distorted) through the profile."""
    h, w = image.shape[:2]
    # another size than the profile's: the intrinsics scaled to it, as `maps --size` and
    # POST /undistort do (another aspect ratio with a warning)
    K = scaled_intrinsics(profile, (w, h))
    if (w, h) != profile.image_size:
        print(
            f"{args.input}: {w}x{h}, the profile ({profile.width}x{profile.height}) scaled to it",
            file=sys.stderr,
        )
    remap = distort_image if args.distort else undistort_image
    out: np.ndarray = remap(
        image,
        K,
        profile.model,
        alpha=args.alpha,
        interpolation=INTERPOLATIONS[args.interpolation],
    )
    return out


# -- points --------------------------------------------------------------------------


def run_points(args: argparse.Namespace) -> int:
    """Undistort (or distort) points read on stdin.

    Read points on stdin, as 'u v' lines or a JSON array of [u, v] pairs, and write them
    undistorted, in pixels of the camera matrix of `undistort maps` with the same --size and
    --alpha (default: the profile's own), in the same form; the matrix is written to stderr.
    Points with no valid pre-image are written as nan (JSON: null) and counted on stderr,
    as are the raw pixels outside the region the calibration's corners covered, beside the
    field they reached.
    With --rays, unit rays 'X Y Z' instead (every field the lens sees, beyond 90 degrees too).
    With --plane: raw pixels in, plane coordinates in mm out (--distort: mm in, raw pixels
    out); --json prints each point's 1 sigma too.
    """
    if args.rays and (args.distort or args.normalized or args.alpha is not None or args.plane):
        raise InvalidInputError(
            "--rays writes unit rays of distorted pixels: it takes no --distort, "
            "--normalized, --alpha or --plane"
        )
    points, as_json = read_stdin_points()
    if args.plane:
        run_plane_points(args, points, as_json)
        return 0
    if args.json or args.pixel_sigma is not None:
        raise InvalidInputError("--json and --pixel-sigma need --plane PLANE.json")
    profile = load_profile(args.profile)
    size = parse_size(args.size) if args.size else profile.image_size
    K, model = scaled_intrinsics(profile, size), profile.model
    new_camera = K.K if args.alpha is None else optimal_new_camera(K, model, size, args.alpha)[0]
    P = None if args.normalized else new_camera
    if args.rays:
        out, P = undistort_points_to_rays(points, K, model), None
    elif args.distort:
        out = distort_points(points, K, model, P=P)
    else:
        out = undistort_points(points, K, model, P=P)
    valid = np.isfinite(out).all(axis=1)
    _write_points(out, as_json)
    field = profile.covered_field(out if args.distort else points, size)
    outside = (
        ""
        if field.covered is None
        else f"; {int((~field.covered).sum())} of {len(points)} point(s) outside the region "
        "the calibration's corners covered"
    )
    _print_field("undistort points", field.sentence, outside)
    if P is not None:
        rows = np.asarray(P, dtype=np.float64).tolist()
        print(f"undistort points: pixels of camera matrix {json.dumps(rows)}", file=sys.stderr)
    if args.distort:
        bad = int((~valid).sum())
        message = f"{bad} of {len(out)} point(s) have no valid image" if bad else None
    else:
        message = invalid_points_message(points, K, model, valid, rays=args.rays)
    if message:
        written = "null" if as_json else "nan"
        print(f"undistort points: {message} (written as {written})", file=sys.stderr)
    return 0


def _write_points(out: FloatArray, as_json: bool) -> None:
    """Points ``(N, 2)`` or rays ``(N, 3)`` on stdout, as lines or one JSON array (null: invalid)."""
    if as_json:
        rows = [row if all(math.isfinite(c) for c in row) else None for row in out.tolist()]
        print(json.dumps(rows))
    else:
        for row in out.tolist():
            print(" ".join(f"{c:.12g}" for c in row))


def read_stdin_points() -> tuple[FloatArray, bool]:
    """Points on stdin, "u v" lines or a JSON array of pairs: ``(points (N, 2), was JSON)``.

    Raises:
        InvalidInputError: naming the line or the problem.
    """
    text = sys.stdin.read()
    as_json = text.lstrip().startswith("[")
    return (_parse_points_json(text) if as_json else _parse_points_lines(text)), as_json


def _parse_points_json(text: str) -> FloatArray:
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InvalidInputError(f"points on stdin are not valid JSON: {exc}") from exc
    if not isinstance(data, list) or not all(
        isinstance(p, list)
        and len(p) == 2
        and all(isinstance(c, int | float) and not isinstance(c, bool) for c in p)
        for p in data
    ):
        raise InvalidInputError("JSON points must be an array of [u, v] number pairs")
    return _finite(np.asarray(data, dtype=np.float64).reshape(-1, 2), "JSON points")


def _parse_points_lines(text: str) -> FloatArray:
    rows = []
    for n, line in enumerate(text.splitlines(), start=1):
        fields = line.split("#", 1)[0].replace(",", " ").split()
        if not fields:
            continue
        try:
            u, v = (float(f) for f in fields)
        except ValueError:
            raise InvalidInputError(
                f"stdin line {n}: expected two numbers 'u v', got {line.strip()!r}"
            ) from None
        rows.append((u, v))
    return _finite(np.asarray(rows, dtype=np.float64).reshape(-1, 2), "points")


def _finite(points: FloatArray, what: str) -> FloatArray:
    if len(points) == 0:
        raise InvalidInputError(f"no {what} on stdin")
    if not np.isfinite(points).all():
        raise InvalidInputError(f"{what} must be finite numbers")
    return points
