"""``undistort report``: the calibration report of a profile as one HTML file.

The profile alone gives f(r), the straight-lines picture and the per-view RMS
it records. The residual pictures need more than a profile holds, so the
command takes what ``undistort calibrate`` was given and printed:

* ``--result FILE``: the full result, ``undistort calibrate --json > FILE``
  (every fitted model, the selection table, the residuals and the poses);
* the calibration inputs -- the same images (``--images``) with the same target
  options (``--target``, ``--pattern``, ``--square``, ...), or ``--points FILE`` -- which place the residuals in the image
  and give the corner coverage (detection is deterministic, so the images
  give back the corners the result was fitted on);
* ``--image``: the picture shown before and after undistortion (default: the
  first calibration image);
* ``--plane PLANE.json`` (repeatable): a measuring plane (``undistort plane --out``)
  estimated with this profile, drawn as its metric view (named by its file name).

Example::

    undistort calibrate --pattern 9x6 --square 25 --model all --out cam.json --json \\
        img/*.png > result.json
    undistort report cam.json -o report.html --result result.json \\
        --pattern 9x6 --square 25 --images img/*.png
"""

from __future__ import annotations

import argparse
import sys
from functools import partial
from pathlib import Path
from typing import Any

from calib.errors import InvalidInputError
from service.cli.calibrate import add_target_arguments, target_from_args
from service.cli.common import add_command, read_result


def register(subparsers: Any) -> None:
    p = add_command(subparsers, "report", run_report)
    p.add_argument(
        "profile", metavar="PROFILE", help="the profile JSON (undistort calibrate --out)"
    )
    p.add_argument(
        "--images", nargs="+", default=[], metavar="IMAGE", help="the calibration images"
    )
    p.add_argument("-o", "--out", required=True, metavar="HTML", help="the report file to write")
    p.add_argument(
        "--result", metavar="FILE", help="the full result JSON (undistort calibrate --json)"
    )
    add_target_arguments(p)
    p.add_argument("--points", metavar="FILE", help="the JSON points file calibrated on")
    p.add_argument("--image", metavar="FILE", help="image shown before/after (default: the first)")
    p.add_argument("--truth", metavar="PROFILE", help="the true camera of simulated data")
    p.add_argument(
        "--previous", metavar="PROFILE", help="the calibration this one replaces (difference map)"
    )
    p.add_argument(
        "--plane",
        action="append",
        default=[],
        metavar="PLANE.json",
        help="a measuring plane of this profile (undistort plane --out), drawn in mm; repeatable",
    )
    p.add_argument("--title", help="page title (default: the profile's file name)")


def run_report(args: argparse.Namespace) -> int:
    """Write the calibration report of a profile as one HTML file.

    Write the calibration report (f(r), straight lines, residuals, coverage, model
    selection, an image before and after, measuring planes in mm) of a profile as one
    self-contained HTML file.
    """
    from calib.calibration import CalibrationResult, ModelComparison
    from calib.profiles import load_profile
    from calib.report import make_report
    from calib.targets import detect_images, load_image, views_from_detections
    from calib.targets.pointsfile import load_points
    from service.cli.planes import load_plane

    profile = load_profile(args.profile)
    result: CalibrationResult | ModelComparison | None = None
    if args.result:
        result = read_result(args.result)
    views = None
    image = None
    image_name = ""
    if args.points and args.images:
        raise InvalidInputError("give either the calibration images or --points, not both")
    if args.points:
        views = list(load_points(args.points).views)
    elif args.images:
        target = target_from_args(args)
        detections = detect_images([(p, partial(load_image, p)) for p in args.images], target)
        views, _ = views_from_detections(detections, target)
        image_name = next((d.name for d in detections if d.ok), args.images[0])
        image = load_image(image_name)
    if args.image:
        image_name, image = args.image, load_image(args.image)
    truth = load_profile(args.truth) if args.truth else None
    planes = {Path(path).stem: load_plane(path, profile) for path in args.plane}
    if len(planes) < len(args.plane):
        raise InvalidInputError("two --plane files have the same name: name them apart")
    report = make_report(
        profile,
        result=result,
        views=views,
        image=image,
        image_name=image_name,
        truth=truth,
        previous=load_profile(args.previous) if args.previous else None,
        planes=planes,
        planes_note="Given with --plane (its file name) for this profile." if planes else "",
        title=args.title or f"Calibration report: {Path(args.profile).name}",
    )
    out = Path(args.out)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(report.html(), encoding="utf-8")
    tmp.replace(out)
    for what, why in report.missing:
        print(f"not drawn: {what} ({why})", file=sys.stderr)
    print(f"report ({len(report.figures)} figures) written to {out}", file=sys.stderr)
    return 0
