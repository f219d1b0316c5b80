"""``undistort uncertainty``, ``undistort verify`` and ``undistort diff``.

``uncertainty`` prints the projection uncertainty at infinity of raw pixels
(a ``--grid`` over the image, or pixels on stdin as "u v" lines or a JSON
array); ``verify`` checks new board images (or a points file) against a
profile with only the poses solved, exiting 0 on pass, 1 on fail and 4 when
the views cannot tell; ``diff``
compares two profiles' projections after the best-fitting rotation. The
mathematics is in docs/conventions.md.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from functools import partial
from typing import Any

from calib.checks.diff import DEFAULT_GRID, projection_diff
from calib.checks.drift import DEFAULT_ALPHA
from calib.checks.uncertainty import (
    COVERS,
    candidate_profiles,
    model_error,
    projection_uncertainty,
    uncertainty_grid,
)
from calib.checks.verify import Verification, verify, verify_detections
from calib.errors import InvalidInputError
from calib.jsonsafe import finite_or_none, json_safe
from calib.profiles import load_profile
from calib.targets import detect_images, load_image
from calib.targets.pointsfile import load_points
from service.cli.calibrate import add_target_arguments, target_from_args
from service.cli.common import add_command, distinct_paths, parse_size, read_result
from service.cli.maps import read_stdin_points

#: Exit code of a verification that fails (errors exit 2, as every command).
EXIT_FAIL = 1
#: Exit code of a verification whose views are too few or too weak to tell.
EXIT_INCONCLUSIVE = 4


def register(subparsers: Any) -> None:
    u = add_command(subparsers, "uncertainty", run_uncertainty)
    u.add_argument("profile", help="profile JSON (with a covariance: calibrated by undistort)")
    u.add_argument("--grid", help="COLUMNSxROWS grid spanning the image instead of stdin pixels")
    u.add_argument("--size", help="image size WIDTHxHEIGHT (default: the profile's)")
    u.add_argument(
        "--result",
        metavar="FILE",
        help="the calibration's full result (undistort calibrate --json): a --model all "
        "comparison's candidate fits measure the model's own error beside the noise",
    )
    u.add_argument(
        "--json",
        action="store_true",
        help='print {"pixels": [...], "sigma": [...], "model_error": {...}} (with --grid also '
        '"covered", the grid and its summary, as GET /cameras/{id}/uncertainty)',
    )

    v = add_command(subparsers, "verify", run_verify)
    v.add_argument("profile", help="profile JSON")
    v.add_argument("images", nargs="*", metavar="IMAGES", help="images of the target")
    add_target_arguments(v)
    v.add_argument("--points", metavar="FILE", help="JSON points file instead of images")
    v.add_argument(
        "--max-rms",
        type=float,
        default=None,
        metavar="PX",
        help="decide by this fixed RMS threshold instead (default: compare with what the "
        "profile's calibration predicts, its noise level and parameter uncertainty)",
    )
    v.add_argument(
        "--alpha",
        type=float,
        default=DEFAULT_ALPHA,
        help=f"false-alarm probability of the default rule (default {DEFAULT_ALPHA:g})",
    )
    v.add_argument("--json", action="store_true", help="print the check as JSON")

    d = add_command(subparsers, "diff", run_diff)
    d.add_argument("a", metavar="A.json", help="first profile")
    d.add_argument("b", metavar="B.json", help="second profile")
    d.add_argument("--size", help="image size WIDTHxHEIGHT (default: A's)")
    d.add_argument("--grid", help=f"COLUMNSxROWS (default {DEFAULT_GRID[0]}x{DEFAULT_GRID[1]})")
    d.add_argument("--json", action="store_true", help="print the statistics and the grid")


def _grid(text: str | None, default: tuple[int, int] | None = None) -> tuple[int, int] | None:
    if text is None:
        return default
    grid = parse_size(text, "--grid")
    if min(grid) < 2:
        raise InvalidInputError(f"--grid needs at least 2 columns and 2 rows, got {text!r}")
    return grid


def _px(value: float | None) -> str:
    return "n/a" if value is None or not math.isfinite(value) else f"{value:.4g} px"


def run_uncertainty(args: argparse.Namespace) -> int:
    """Projection uncertainty of raw pixels (1 sigma, worst direction, px).

    Projection uncertainty at infinity of raw pixels from the profile's parameter
    covariance: over a --grid spanning the image, or for pixels on stdin ('u v' lines or a
    JSON array of pairs).
    """
    profile = load_profile(args.profile)
    size = parse_size(args.size) if args.size else None
    grid = _grid(args.grid)
    as_json = bool(args.json)
    result = read_result(args.result) if args.result else None
    document: dict[str, Any] = {}
    if grid is not None:
        g = uncertainty_grid(profile, grid, size)
        pixels, sigma = g.pixels.reshape(-1, 2), g.sigma.ravel()
        s = g.summary()
        document = g.to_dict()  # what GET /cameras/{id}/uncertainty answers, summary included
        print(
            f"uncertainty: median {_px(s['median_covered'])}, max {_px(s['max_covered'])} "
            f"where the data are; max {_px(s['max'])} over the image (extrapolated outside "
            f"the data)\ncovers {COVERS}",
            file=sys.stderr,
        )
    else:
        pixels, from_json = read_stdin_points()
        as_json = as_json or from_json
        sigma = projection_uncertainty(profile, pixels, size)
    error = model_error(profile, candidate_profiles(profile, result), size)
    hint = "" if error.measured or args.result else " (--result FILE gives a comparison's)"
    print(f"model error: {error.text()}{hint}", file=sys.stderr)
    if as_json:
        values = [finite_or_none(float(x)) for x in sigma]
        plain = {"pixels": pixels.tolist(), "sigma": values, "covers": COVERS}
        # a grid's document: what HTTP answers
        print(json.dumps({**(document or plain), "model_error": error.to_dict()}))
    else:
        for (u, v), s_px in zip(pixels.tolist(), sigma.tolist(), strict=True):
            print(f"{u:.6g} {v:.6g} {s_px:.6g}")
    return 0


def run_verify(args: argparse.Namespace) -> int:
    """Check a running camera against its profile (exit 0 pass, 1 fail, 4 inconclusive).

    Fit only the board poses of new images (or a points file) with the profile fixed and
    compare the residuals with what the profile's calibration predicts (its noise level and
    parameter uncertainty), or with a fixed --max-rms.
    """
    profile = load_profile(args.profile)
    result: Verification
    if args.points:
        if args.images:
            raise InvalidInputError("give either images or --points, not both")
        points = load_points(args.points)
        result = verify(profile, list(points.views), points.image_size, args.max_rms, args.alpha)
    else:
        if not args.images:
            raise InvalidInputError("no images given (or use --points FILE)")
        target = target_from_args(args)
        images = [(path, partial(load_image, path)) for path in distinct_paths(args.images)]
        detections = detect_images(images, target)
        for det in detections:
            if not det.ok:
                print(f"{det.name}: skipped ({det.reason})", file=sys.stderr)
        result = verify_detections(profile, detections, target, args.max_rms, args.alpha)
    text = "\n".join(_verify_lines(result))
    if args.json:
        print(json.dumps(json_safe(result.to_dict()), indent=2, allow_nan=False))
        print(text, file=sys.stderr)
    else:
        print(text)
        for view in result.views:
            print(f"  {view.name}: RMS {view.rms:.4g} px, worst {view.worst_px:.4g} px")
    codes = {"pass": 0, "fail": EXIT_FAIL, "inconclusive": EXIT_INCONCLUSIVE}
    return codes[result.verdict]


def _verify_lines(result: Verification) -> list[str]:
    """The check in words: verdict and rule, RMS, estimated change, disagreeing regions."""
    worst = result.worst
    aside = sum(v.set_aside for v in result.views)
    lines = [
        f"verify: {result.verdict} by rule {result.rule}: {result.reason}",
        f"  RMS {result.rms:.4g} px over all corners, {_px(result.rms_inliers)} over the "
        f"{sum(v.points for v in result.views) - aside} kept ({aside} set aside); worst "
        f"corner {worst.worst_px:.4g} px in {worst.name} #{worst.worst_index}",
    ]
    drift = result.drift
    if drift is not None and drift.change_px is not None:
        c = drift.change_px
        lines.append(
            f"  estimated change of the projection over the calibration's data region: "
            f"median {c['median']:.3g} px, max {c['max']:.3g} +- {c['sigma_at_max']:.2g} px (1 sigma)"
        )
    if drift is not None:
        off = [r["region"] for r in drift.regions if r["disagrees"]]
        if off:
            lines.append(f"  residuals disagree in: {', '.join(off)}")
    return lines


def run_diff(args: argparse.Namespace) -> int:
    """Pixel difference of two profiles after the best-fitting rotation.

    How differently two calibrations project (as mrcal-show-projection-diff): median, p95
    and max over the image and over the region both data cover.
    """
    a, b = load_profile(args.a), load_profile(args.b)
    size = parse_size(args.size) if args.size else None
    result = projection_diff(a, b, size, _grid(args.grid) or DEFAULT_GRID)
    whole = result.stats()
    text = (
        f"diff: median {_px(whole['median'])}, p95 {_px(whole['p95'])}, "
        f"max {_px(whole['max'])} over the image"
    )
    if result.covered.any():
        c = result.stats(result.covered)
        text += f"; median {_px(c['median'])}, max {_px(c['max'])} where both data are"
    text += f" (rotation fitted over the {result.fit_region})"
    if args.json:
        print(json.dumps(result.to_dict(), allow_nan=False))
        print(text, file=sys.stderr)
    else:
        print(text)
    return 0
