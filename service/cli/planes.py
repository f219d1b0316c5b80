"""``undistort plane``, and the ``--plane`` forms of ``maps``, ``image`` and ``points``.

``plane`` estimates a measurement plane (calib.planes) from one image of a target lying on
it (or a one-view points file), the profile held, and writes it as JSON. With
``--plane PLANE.json``, ``maps`` writes metric tables (a top view of a region of the plane
at ``--mm-per-pixel``), ``image`` writes that top view of one image, and ``points``
turns raw pixels into plane millimetres (``--distort``: the other way), ``--json`` with
each point's 1 sigma.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from calib.camera import FloatArray
from calib.errors import InvalidInputError
from calib.planes import (
    DEFAULT_PLANE_MAX_RMS,
    Plane,
    check_plane,
    estimate_plane,
    metric_image,
    metric_maps,
    mm_per_pixel,
    parse_region,
    pixels_to_plane,
    plane_to_pixels,
)
from calib.planes.measure import COVERS
from calib.profiles import Profile, load_profile
from calib.targets import Target, load_image
from calib.targets.pointsfile import load_points
from service.cli.calibrate import add_target_arguments, target_from_args
from service.cli.common import add_command


def register(subparsers: Any) -> None:
    p = add_command(subparsers, "plane", run_plane)
    p.add_argument("profile", help="profile JSON of the camera")
    p.add_argument("image", nargs="?", metavar="IMAGE", help="image of the target on the plane")
    add_target_arguments(p)
    p.add_argument(
        "--points", metavar="FILE", help="a one-view JSON points file instead of an image"
    )
    p.add_argument(
        "--thickness",
        type=float,
        default=0.0,
        metavar="MM",
        help="target thickness: the plane lies this far behind the target's face (default 0)",
    )
    p.add_argument(
        "--max-rms",
        type=float,
        default=DEFAULT_PLANE_MAX_RMS,
        metavar="PX",
        help=f"refuse a view whose reprojection RMS is above this (default {DEFAULT_PLANE_MAX_RMS:g} px)",
    )
    p.add_argument("--out", required=True, metavar="PLANE.json", help="the plane file to write")


def add_plane_arguments(parser: argparse.ArgumentParser, metric: bool) -> None:
    """``--plane`` (and, for maps and images, ``--mm-per-pixel`` and ``--region``)."""
    parser.add_argument(
        "--plane",
        metavar="PLANE.json",
        help="measure on this plane (written by `undistort plane`)",
    )
    if metric:
        parser.add_argument(
            "--mm-per-pixel",
            type=float,
            metavar="S",
            help="with --plane: the top view's scale, mm per output pixel",
        )
        parser.add_argument(
            "--region",
            metavar="X0,Y0,X1,Y1",
            help="with --plane: the rectangle of the plane shown (mm, the plane's frame); "
            "a negative X0 needs the = form: --region=-10,-10,250,160",
        )


def run_plane(args: argparse.Namespace) -> int:
    """Estimate a measurement plane from one image of a target lying on it.

    Estimate the pose of the plane a target lies on (an image of it, or a one-view points
    file), the profile held, with --thickness moving it from the target's face; print the
    pose, the view's RMS and the mm per pixel at the image centre, and write the plane.
    """
    profile = load_profile(args.profile)
    target: Target | None = None
    if args.points:
        if args.image:
            raise InvalidInputError("give either an image or --points, not both")
        points = load_points(args.points)
        if len(points.views) != 1:
            raise InvalidInputError(
                f"a plane is estimated from one view; {args.points!r} holds {len(points.views)}"
            )
        _same_size(profile, points.image_size, args.points)
        view = points.views[0]
        obj, pixels = view.object_points, view.image_points
        if args.pattern is not None and args.square is not None:
            target = target_from_args(args)  # only to name a symmetric target
    else:
        if not args.image:
            raise InvalidInputError("no image given (or use --points FILE)")
        target = target_from_args(args)
        image = load_image(args.image)
        _same_size(profile, (image.shape[1], image.shape[0]), args.image)
        detection = target.detect(image, args.image)
        if not detection.ok or detection.corners is None:
            raise InvalidInputError(
                f"{args.image}: no {target.description} found ({detection.reason})"
            )
        obj, pixels = target.object_points_of(detection), detection.corners
    plane = estimate_plane(
        profile,
        obj,
        pixels,
        thickness=args.thickness,
        max_rms_px=args.max_rms,
        target=target,
    )
    _write_text(args.out, plane.to_json() + "\n")
    for line in plane_summary(profile, plane):
        print(line)
    if plane.ambiguity:
        print(f"undistort plane: warning: {plane.ambiguity}", file=sys.stderr)
    return 0


def plane_summary(profile: Profile, plane: Plane) -> list[str]:
    """The plane in words: pose, RMS, distance, tilt, mm per pixel at the image centre."""
    angle = math.degrees(float(np.linalg.norm(plane.rvec)))
    tilt = math.degrees(math.acos(min(1.0, abs(float(plane.normal[2])))))
    s = plane.pose_sigma
    scale = mm_per_pixel(profile, plane)
    lines = [
        f"plane: {plane.n_points} points, RMS {plane.rms_px:.4g} px, thickness {plane.thickness:g} mm",
        f"  rvec {_vec(plane.rvec)} rad ({angle:.3f} deg), 1 sigma {_vec(s[:3], '.2g')}",
        f"  tvec {_vec(plane.tvec)} mm, 1 sigma {_vec(s[3:], '.2g')}",
        f"  distance {plane.distance_mm:.4g} mm, tilt {tilt:.2f} deg from facing the camera",
        "  mm per pixel at the image centre: "
        + ("none (the centre's ray misses the plane)" if scale is None else f"{scale:.5g}"),
    ]
    if plane.ambiguity:
        lines.append(f"  ambiguous orientation: {plane.ambiguity}")
    return lines


def _vec(v: FloatArray, fmt: str = ".6g") -> str:
    return "[" + ", ".join(f"{x:{fmt}}" for x in v.tolist()) + "]"


def load_plane(path: str, profile: Profile) -> Plane:
    """The plane file, checked against the profile's image size.

    Raises:
        InvalidInputError: unreadable, not a plane, or of another camera size.
    """
    try:
        text = Path(path).read_bytes()
    except OSError as exc:
        raise InvalidInputError(f"cannot read plane {path!r}: {exc.strerror}") from exc
    plane = Plane.from_json(text)
    check_plane(profile, plane)
    return plane


def metric_options(args: argparse.Namespace) -> tuple[float, tuple[float, float, float, float]]:
    """``--mm-per-pixel`` and ``--region``, both required with ``--plane``; no --size, --alpha.

    Raises:
        InvalidInputError: a missing option or one that does not apply to a plane.
    """
    if args.mm_per_pixel is None or args.region is None:
        raise InvalidInputError("--plane needs --mm-per-pixel S and --region X0,Y0,X1,Y1")
    refused = [
        name
        for name, given in (
            ("--size", args.size is not None),
            ("--alpha", args.alpha is not None),
            ("--direction", getattr(args, "direction", "undistort") != "undistort"),
            ("--distort", getattr(args, "distort", False) is True),
        )
        if given
    ]
    if refused:
        raise InvalidInputError(f"{', '.join(refused)} do not apply to a metric view (--plane)")
    return args.mm_per_pixel, parse_region(args.region)


def no_metric_options(args: argparse.Namespace) -> None:
    """Refuse ``--mm-per-pixel`` / ``--region`` without ``--plane``."""
    if args.mm_per_pixel is not None or args.region is not None:
        raise InvalidInputError("--mm-per-pixel and --region need --plane PLANE.json")


def run_plane_maps(args: argparse.Namespace) -> bytes:
    """The metric tables of ``maps --plane`` as .npz bytes; a line of what they are."""
    from service.maps_service import npz_bytes

    scale, region = metric_options(args)
    profile = load_profile(args.profile)
    plane = load_plane(args.plane, profile)
    tables = metric_maps(profile, plane, scale, region, args.map_type)
    h, w = tables.map1.shape[:2]
    x, y, rw, rh = tables.roi
    print(
        f"{args.out}: {w}x{h} metric tables ({args.map_type}) of the plane's "
        f"[{', '.join(f'{c:g}' for c in region)}] mm at {scale:g} mm per pixel, "
        f"roi x={x} y={y} w={rw} h={rh}, {100 * tables.valid.mean():.2f}% valid"
    )
    return npz_bytes(tables)


def run_plane_image(
    args: argparse.Namespace, profile: Profile, image: np.ndarray, interpolation: int
) -> np.ndarray:
    """The top view of ``image --plane``."""
    scale, region = metric_options(args)
    plane = load_plane(args.plane, profile)
    return metric_image(profile, plane, image, scale, region, interpolation=interpolation)


def run_plane_points(args: argparse.Namespace, points: FloatArray, as_json: bool) -> None:
    """``points --plane``: pixels to mm (``--distort``: mm to pixels), ``--json`` with sigma."""
    if args.size is not None or args.alpha is not None or args.normalized:
        raise InvalidInputError("--size, --alpha and --normalized do not apply with --plane")
    profile = load_profile(args.profile)
    plane = load_plane(args.plane, profile)
    sources: tuple[str, ...] = ("profile", "pose") if args.json else ()
    if args.json and args.pixel_sigma:
        sources = (*sources, "pixel")
    if args.distort:
        got = plane_to_pixels(profile, plane, points, sources=sources)
    else:
        got = pixels_to_plane(
            profile, plane, points, sources=sources, pixel_sigma_px=args.pixel_sigma or 0.0
        )
    rows = _rows(got.points)
    if args.json:
        assert got.sigma is not None
        sigma = _rows(got.sigma)
        units = "px" if args.distort else "mm"
        print(
            json.dumps(
                {"points": rows, "sigma": sigma, "units": units, "sigma_covers": list(sources)},
                allow_nan=False,
            )
        )
        print(f"undistort points: sigma covers {COVERS}", file=sys.stderr)
    elif as_json:
        print(json.dumps(rows))
    else:
        for row in rows:
            print("nan nan" if row is None else f"{row[0]:.12g} {row[1]:.12g}")
    bad = rows.count(None)
    if bad:
        what = "do not project" if args.distort else "have rays that miss the plane"
        print(
            f"undistort points: {bad} of {len(rows)} point(s) {what} (written as null/nan)",
            file=sys.stderr,
        )


def _rows(values: FloatArray) -> list[list[float] | None]:
    """Pairs as lists, None for a pair that is not finite (no value: JSON null, text nan)."""
    return [[a, b] if math.isfinite(a + b) else None for a, b in values.tolist()]


def _same_size(profile: Profile, size: tuple[int, int], name: str) -> None:
    if tuple(size) != tuple(profile.image_size):
        raise InvalidInputError(
            f"{name} is {size[0]}x{size[1]} but the profile is of {profile.width}x{profile.height} "
            "images: a plane is estimated in the profile's own image size"
        )


def _write_text(path: str, text: str) -> None:
    target = Path(path)
    tmp = target.with_name(target.name + ".tmp")
    try:
        tmp.write_text(text)
        tmp.replace(target)
    except OSError as exc:
        raise InvalidInputError(f"cannot write {path!r}: {exc.strerror}") from exc
