"""``undistort calibrate`` and ``undistort simulate``.

``calibrate`` detects a target (chessboard, ChArUco board or circle grid) in
every image (or reads a JSON points file), fits one model or all of them, prints a summary table (or the full
result as JSON with ``--json``) and writes the profile with ``--out``.
``simulate`` runs the seed's virtual-camera experiment and prints its table.
"""

from __future__ import annotations

import argparse
import json
import sys
from functools import partial
from typing import Any, TextIO

from calib.calibration import (
    FAIL,
    CalibrationResult,
    ModelComparison,
    QualityPolicy,
    Verdict,
    calibrate_images,
)
from calib.calibration.refine import FIX_NAMES, parse_fix
from calib.calibration.results import outcome
from calib.errors import CalibError, InvalidInputError
from calib.models.keys import DEFAULT_MODEL, DEFAULT_SEGMENTS, model_key_choices, parse_model_key
from calib.targets import DEFAULT_TARGET, DICTIONARIES, TARGETS, Target, load_image, make_target
from service.cli.common import add_command, distinct_paths
from service.cli.profiles import add_output_arguments, write_profile_file

BAR_WIDTH = 30


def register(subparsers: Any) -> None:
    p = add_command(subparsers, "calibrate", run_calibrate)
    p.add_argument("images", nargs="*", metavar="IMAGES", help="images of the target")
    add_target_arguments(p)
    p.add_argument(
        "--model",
        default=DEFAULT_MODEL,
        type=_model_key,
        help=(
            f"lens model: one of {', '.join(model_key_choices())} or ID-K such as "
            "piecewise-6; 'all' fits and compares every model, 'auto' picks one "
            f"(default {DEFAULT_MODEL})"
        ),
    )
    p.add_argument(
        "--segments",
        type=int,
        default=DEFAULT_SEGMENTS,
        help=f"segments of the piecewise model (default {DEFAULT_SEGMENTS})",
    )
    p.add_argument(
        "--fix",
        type=_fix_flags,
        default=frozenset(),
        metavar="FLAGS",
        help=f"parameters to hold, comma-separated: {', '.join(FIX_NAMES)} (default none)",
    )
    p.add_argument(
        "--no-outlier-rejection",
        dest="outlier_rejection",
        action="store_false",
        help="keep every corner (default: reject corners beyond k robust sigmas and refit)",
    )
    p.add_argument(
        "--quality",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        type=_threshold,
        help="override a threshold of the quality gate, e.g. fail_rms_px=3 (repeatable; "
        f"names: {', '.join(QualityPolicy.names())})",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="write the profile even when the quality gate fails the fit (exit code stays 3)",
    )
    p.add_argument("--points", metavar="FILE", help="JSON points file instead of images")
    p.add_argument(
        "--out",
        metavar="PROFILE",
        help="write the profile here (.json; .yaml OpenCV, .ros.yaml ROS camera_info)",
    )
    add_output_arguments(p)
    p.add_argument("--json", action="store_true", help="print the full result as JSON on stdout")

    s = add_command(subparsers, "simulate", run_simulate)
    s.add_argument(
        "--camera", type=int, choices=(1, 2), default=1, help="virtual camera (default 1)"
    )
    s.add_argument("--trials", type=int, default=8, help="independent noise draws (default 8)")
    s.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    s.add_argument("--json", action="store_true", help="print the table as JSON")


def _fix_flags(text: str) -> frozenset[str]:
    try:
        return parse_fix(text)
    except CalibError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _threshold(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    try:
        if not sep:
            raise InvalidInputError(f"expected NAME=VALUE, got {text!r}")
        QualityPolicy().with_overrides({name.strip(): value.strip()})
    except (CalibError, ValueError) as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return name.strip(), float(value)


def _model_key(text: str) -> str:
    """argparse type: the one model-key grammar (:mod:`calib.models.keys`)."""
    try:
        parse_model_key(text)
    except CalibError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def add_target_arguments(p: argparse.ArgumentParser) -> None:
    """The target options (``--target --pattern --square --marker --dictionary``)."""
    p.add_argument(
        "--target",
        default=DEFAULT_TARGET,
        choices=tuple(TARGETS),
        help=f"the calibration target (default {DEFAULT_TARGET})",
    )
    p.add_argument(
        "--pattern",
        help=(
            "COLUMNSxROWS as OpenCV takes it: inner corners of a chessboard (e.g. 9x6), "
            "squares of a ChArUco board (e.g. 11x8), circles of a grid (e.g. 4x11)"
        ),
    )
    p.add_argument(
        "--square",
        type=float,
        help="square side (chessboard, ChArUco) or circle spacing (grids) in your units",
    )
    p.add_argument("--marker", type=float, help="ChArUco marker side, in the square's units")
    p.add_argument(
        "--dictionary",
        metavar="NAME",
        help=f"ChArUco dictionary, an OpenCV name such as DICT_5X5_100 ({len(DICTIONARIES)} known)",
    )
    p.add_argument(
        "--legacy",
        action="store_true",
        help="ChArUco board drawn by OpenCV before 4.6 (its layout differs for even row counts)",
    )


def target_from_args(args: argparse.Namespace) -> Target:
    """The target the options describe.

    Raises:
        InvalidInputError: a missing pattern or square size, or invalid target options.
    """
    if args.pattern is None or args.square is None:
        raise InvalidInputError(f"{args.target} images need --pattern COLSxROWS and --square SIZE")
    return make_target(
        args.target, args.pattern, args.square, args.marker, args.dictionary, args.legacy
    )


class ProgressBar:
    """Progress of a calibration on a stream (stderr by default).

    On a terminal a tqdm bar redrawn in place; otherwise (a log file, a pipe) one
    plain line per update, so the log stays readable.
    """

    def __init__(self, stream: TextIO | None = None) -> None:
        self.stream = sys.stderr if stream is None else stream
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._bar: Any = None

    def __call__(self, stage: str, fraction: float) -> None:
        percent = round(100 * min(max(fraction, 0.0), 1.0))
        if not self.tty:
            filled = round(BAR_WIDTH * percent / 100)
            bar = "#" * filled + "." * (BAR_WIDTH - filled)
            self.stream.write(f"[{bar}] {percent:3d}% {stage}\n")
            self.stream.flush()
            return
        if self._bar is None:
            from tqdm import tqdm

            self._bar = tqdm(
                total=100,
                file=self.stream,
                bar_format="{percentage:3.0f}%|{bar:" + str(BAR_WIDTH) + "}| {desc}",
                dynamic_ncols=True,
            )
        self._bar.n = percent
        self._bar.set_description_str(stage, refresh=False)
        self._bar.refresh()

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


def run_calibrate(args: argparse.Namespace) -> int:
    """Calibrate a camera from target images or a points file.

    Calibrate a camera (Zhang's method, full refinement of every parameter) from images of a
    chessboard, ChArUco board or circle grid, or a JSON points file, and write its profile.
    """
    from calib.calibration import calibrate
    from calib.targets.pointsfile import load_points

    bar = ProgressBar()
    fit_options: dict[str, Any] = {
        "fix": args.fix,
        "outlier_rejection": args.outlier_rejection,
        "quality": QualityPolicy().with_overrides(dict(args.quality)),
    }
    try:
        if args.points:
            if args.images:
                raise InvalidInputError("give either images or --points, not both")
            points = load_points(args.points)
            result = calibrate(
                list(points.views),
                points.image_size,
                args.model,
                segments=args.segments,
                progress=bar,
                **fit_options,
            )
        else:
            if not args.images:
                raise InvalidInputError("no images given (or use --points FILE)")
            target = target_from_args(args)
            # read and decoded when detected: on every core, a few images at a time
            paths = distinct_paths(args.images)
            images = [(path, partial(load_image, path)) for path in paths]
            detections, result = calibrate_images(
                images,
                target,
                args.model,
                segments=args.segments,
                progress=bar,
                **fit_options,
            )
            bar.close()
            for d in detections:
                if not d.ok:
                    print(f"{d.name}: skipped ({d.reason})", file=sys.stderr)
    finally:
        bar.close()
    chosen = outcome(result)
    best, verdict, failed = chosen.fit, chosen.verdict, chosen.rejected
    if args.out and (not failed or args.force):
        write_profile_file(best.to_profile(), args.out, args)
    if args.json:
        out = result.to_dict()
        out["verdict"] = chosen.verdict_record()
        print(json.dumps(out, indent=2, allow_nan=False))
        print(summary(result), file=sys.stderr)
    else:
        print(summary(result))
    print(verdict_text(best.name, verdict), file=sys.stderr)
    if args.out:
        if failed and not args.force:
            print(
                f"no profile written: the quality gate failed {best.name} "
                "(--force writes it anyway)",
                file=sys.stderr,
            )
        else:
            print(f"profile ({best.name}) written to {args.out}", file=sys.stderr)
    return EXIT_REJECTED if failed else 0


#: Exit code of a calibration the quality gate failed (2 is a library error).
EXIT_REJECTED = 3


def verdict_text(name: str, verdict: Verdict) -> str:
    """The verdict and its reasons, one per line, failures first."""
    lines = [f"quality gate ({name}): {verdict.status.upper()}"]
    for r in sorted(verdict.reasons, key=lambda r: r.level != FAIL):
        lines.append(f"  {r.level}: [{r.check}] {r.message}")
    return "\n".join(lines)


def summary(result: CalibrationResult | ModelComparison) -> str:
    """A readable table: one row per fitted model, then the selection."""
    fits = result.fits if isinstance(result, ModelComparison) else {result.name: result}
    header = (
        f"{'model':<15} {'N':>5} {'p':>2} {'J (px^2)':>11} {'RMS (px)':>9} {'GAIC':>11} "
        f"{'GMDL':>11} {'alpha':>9} {'gamma':>8} {'beta':>9} {'u0':>8} {'v0':>8}  distortion"
    )
    lines = [header, "-" * len(header)]
    for key, f in fits.items():
        status = "" if f.verdict is None else f"  [{f.verdict.status}]"
        k = f.intrinsics
        params = " ".join(f"{n}={v:.6g}" for n, v in f.model.params.items())
        if f.r2 is not None:
            params += f" r2={f.r2:.6g}"
        if "theta2" in f.model.options:
            params += f" theta2={f.model.options['theta2']:.6g}"
        if not f.monotonic:
            params += "  (not monotonic to the image corners)"
        if not f.usable:
            params += f"  NOT USABLE: {f.unusable_reason}"
        params += status
        lines.append(
            f"{key:<15} {f.N:>5} {f.p:>2} {f.J:>11.4f} {f.rms:>9.5f} {_num(f.gaic):>11} "
            f"{_num(f.gmdl):>11} {k.alpha:>9.3f} {k.gamma:>8.4f} {k.beta:>9.3f} {k.u0:>8.3f} "
            f"{k.v0:>8.3f}  {params}"
        )
    if isinstance(result, ModelComparison):
        sel = result.selection
        lines.append("")
        lines.append(
            f"GAIC prefers {sel['gaic']}, GMDL prefers {sel['gmdl']} "
            f"(noise eps^2 = {sel['eps2']:.5g} px^2 from {sel['reference']}); "
            f"auto choice (closed-form inverse): {sel['auto']}"
            + (f" ({sel['auto_field']})" if sel.get("auto_field") else "")
        )
        for key, reason in result.failed.items():
            lines.append(f"{key}: failed ({reason})")
    else:
        per_view = ", ".join(f"{n} {v:.3f}" for n, v in result.per_view_rms.items())
        lines.append(f"per-view RMS: {per_view}")
    best = result.best if isinstance(result, ModelComparison) else result
    lines.append(
        f"{best.name}: RMS {best.rms:.5f} px over {best.N} inliers, {best.rms_all:.5f} px over "
        f"all {len(best.residuals)} corners; {best.n_outliers} ({100 * best.n_outliers / max(len(best.residuals), 1):.1f} %) rejected as outliers"
    )
    return "\n".join(lines)


def _num(value: float | None) -> str:
    return "-" if value is None else f"{value:.4f}"


def run_simulate(args: argparse.Namespace) -> int:
    """The seed's virtual-camera experiment.

    Fit every model on noisy views of virtual camera 1 or 2 (model.md section 7)."""
    from calib.simulate import virtual_camera
    from calib.trials import run_trials

    if args.trials < 1:
        raise InvalidInputError(f"--trials must be >= 1, got {args.trials}")
    bar = ProgressBar()
    try:
        report = run_trials(virtual_camera(args.camera), args.trials, seed=args.seed, progress=bar)
    finally:
        bar.close()
    if args.json:
        print(json.dumps(report.to_dict(), indent=2, allow_nan=False))
    else:
        print(
            f"virtual {report.camera}: {report.trials} trials, noise {report.noise} px, "
            f"truth {report.truth['model']} {report.truth['params']}"
        )
        print(report.table())
    return 0
