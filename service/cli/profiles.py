"""``undistort export``, and the profile files every subcommand reads and writes.

Wherever the command takes a profile it reads our JSON, OpenCV FileStorage YAML
or ROS camera_info YAML (:func:`calib.profiles.formats.load_profile`, by content); where
it writes one (``calibrate --out``, ``export``) the file name picks the format:
``.yaml``/``.yml`` OpenCV, ``.ros.yaml``/``.ros.yml`` ROS, anything else JSON
(``--format`` overrides). A lens those YAML formats cannot express (piecewise,
r1r2, piecewise-theta) is refused unless ``--approximate``: then the closest OpenCV
model over the valid image area (the fisheye one for an angular lens) is written and
its largest deviation in px stated, refused above ``--max-deviation`` (default
:data:`calib.profiles.approximate.MAX_DEVIATION_PX`). ``--approximate`` with a JSON
output turns a ``kannala-brandt`` lens (iterative inverse) into the closest
``piecewise-theta`` one (closed-form inverse), its deviation stated the same way
(:func:`calib.profiles.approximate.approximation_for` is the rule).
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from calib.errors import InvalidInputError
from calib.profiles import PROFILE_FORMATS, Profile, load_profile, output_format, save_profile
from calib.profiles.approximate import MAX_DEVIATION_PX, approximation_for
from calib.profiles.formats import interchange_vector
from service.cli.common import add_command


def register(subparsers: Any) -> None:
    p = add_command(subparsers, "export", run_export)
    p.add_argument("profile", metavar="PROFILE", help="profile file (JSON, OpenCV or ROS YAML)")
    p.add_argument("out", metavar="OUT", help="file to write")
    add_output_arguments(p)


def add_output_arguments(parser: argparse.ArgumentParser) -> None:
    """``--format``, ``--approximate`` and ``--max-deviation`` of a command that writes a profile."""
    parser.add_argument(
        "--format",
        choices=PROFILE_FORMATS,
        help="format of the written profile (default: by its file name)",
    )
    parser.add_argument(
        "--approximate",
        action="store_true",
        help=(
            "for a lens OpenCV/ROS YAML cannot express, write the closest OpenCV model "
            "fitted over the valid image area (fisheye for a wide-angle lens); for JSON, "
            "a kannala-brandt lens as the closest piecewise-theta one (closed-form "
            "inverse); the largest deviation is printed"
        ),
    )
    parser.add_argument(
        "--max-deviation",
        type=float,
        default=MAX_DEVIATION_PX,
        metavar="PX",
        help=f"refuse an approximation deviating more than this (default {MAX_DEVIATION_PX} px)",
    )


def write_profile_file(profile: Profile, path: str, args: argparse.Namespace) -> None:
    """Write ``profile`` to ``path`` as the output arguments say; report on stderr."""
    fmt = output_format(path, args.format)
    approx = approximation_for(profile, fmt, args.max_deviation) if args.approximate else None
    if approx is not None:
        print(
            f"{path}: the {profile.model.id} lens approximated by {approx.by}: "
            f"largest deviation {approx.max_deviation_px:.3g} px, RMS "
            f"{approx.rms_deviation_px:.3g} px over {approx.points} pixels of the valid image "
            f"area (limit {args.max_deviation:g} px)",
            file=sys.stderr,
        )
        profile = approx.profile
    try:
        save_profile(profile, path, fmt)
    except InvalidInputError as exc:
        if fmt == "json" or interchange_vector(profile.model) is not None:
            raise
        raise InvalidInputError(
            f"{exc}, or --approximate to write the closest OpenCV model (refused when it "
            f"deviates more than --max-deviation, {args.max_deviation:g} px)"
        ) from exc


def run_export(args: argparse.Namespace) -> int:
    """Convert a profile between JSON, OpenCV YAML and ROS camera_info YAML.

    Read a profile (JSON, OpenCV or ROS YAML) and write it in the format its new name says
    (.json, .yaml/.yml OpenCV, .ros.yaml ROS) or --format gives.
    """
    profile = load_profile(args.profile)
    write_profile_file(profile, args.out, args)
    print(f"{args.out}: {output_format(args.out, args.format)} profile written", file=sys.stderr)
    return 0
