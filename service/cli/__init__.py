"""The ``undistort`` command.

Each subcommand lives in its own module of this package and exposes
``register(subparsers)``; :func:`main` collects them. Library errors
(:class:`calib.errors.CalibError`) become a message on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from calib.errors import CalibError

#: Exit code when stdout's reader closed the pipe (128 + SIGPIPE, as a shell reports it).
EXIT_BROKEN_PIPE = 141

# Subcommand modules, in the order `undistort --help` lists them.
COMMAND_MODULES = (
    "service.cli.calibrate",
    "service.cli.maps",
    "service.cli.profiles",
    "service.cli.report",
    "service.cli.uncertainty",
    "service.cli.serve",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="undistort",
        description="Precision lens calibration and undistortion (piecewise radial models).",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:  # `pip install undistort` is the library alone
            raise SystemExit(
                f"undistort: the command needs the service's dependencies ({exc.name} is "
                "missing): pip install 'undistort[service]'"
            ) from exc
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        code = args.func(args)
        sys.stdout.flush()  # a reader that went away (`| head`) shows here, not at exit
    except BrokenPipeError:
        # as a command killed by SIGPIPE: no traceback; stdout to devnull so the
        # interpreter's last flush cannot fail again
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_BROKEN_PIPE
    except CalibError as exc:
        print(f"undistort {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    return int(code or 0)


if __name__ == "__main__":
    sys.exit(main())
