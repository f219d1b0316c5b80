"""The ``undistort`` command.

Each subcommand lives in its own module of this package and exposes
``register(subparsers)``; :func:`main` collects them. Library errors
(:class:`calib.errors.CalibError`) become a message on stderr and exit code 2.

The arguments are parsed before anything heavy is imported: ``undistort --help``
(and a mistyped command) reads each command's name and summary from its module's
source (:func:`commands`: the ``add_command(subparsers, NAME, run)`` calls and the
first line of ``run``'s docstring) without importing it, and only the module of the
command given is imported (with OpenCV, scipy, the service's stack as it needs).
"""

from __future__ import annotations

import argparse
import ast
import importlib
import importlib.util
import os
import sys
from collections.abc import Sequence
from functools import cache

#: Exit code when stdout's reader closed the pipe (128 + SIGPIPE, as a shell reports it).
EXIT_BROKEN_PIPE = 141

# Subcommand modules, in the order `undistort --help` lists them.
COMMAND_MODULES = (
    "service.cli.calibrate",
    "service.cli.maps",
    "service.cli.planes",
    "service.cli.profiles",
    "service.cli.report",
    "service.cli.uncertainty",
    "service.cli.serve",
)

DESCRIPTION = "Precision lens calibration and undistortion (piecewise radial models)."


@cache
def commands() -> dict[str, tuple[str, str]]:
    """Command name -> ``(module, summary)``, read from the modules' source (not imported)."""
    out: dict[str, tuple[str, str]] = {}
    for module in COMMAND_MODULES:
        spec = importlib.util.find_spec(module)
        if spec is None or spec.origin is None:
            raise RuntimeError(f"command module {module} not found")
        with open(spec.origin, encoding="utf-8") as fh:
            tree = ast.parse(fh.read(), spec.origin)
        docs = {
            f.name: (ast.get_docstring(f) or "").split("\n", 1)[0]
            for f in ast.walk(tree)
            if isinstance(f, ast.FunctionDef)
        }
        for call in ast.walk(tree):
            if (
                isinstance(call, ast.Call)
                and isinstance(call.func, ast.Name)
                and call.func.id == "add_command"
                and len(call.args) == 3
                and isinstance(call.args[1], ast.Constant)
                and isinstance(call.args[2], ast.Name)
            ):
                out[str(call.args[1].value)] = (module, docs.get(call.args[2].id, ""))
    return out


def _top_parser() -> tuple[argparse.ArgumentParser, argparse._SubParsersAction]:  # type: ignore[type-arg]
    parser = argparse.ArgumentParser(prog="undistort", description=DESCRIPTION)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    return parser, sub


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser; with ``command``, that command's arguments in full (its module imported).

    Without it, every command by name and summary only (nothing imported).
    """
    parser, sub = _top_parser()
    known = commands()
    if command not in known:
        for name, (_, summary) in known.items():
            sub.add_parser(name, help=summary)
        return parser
    module_name = known[command][0]
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:  # `pip install undistort` is the library alone
        raise SystemExit(
            f"undistort: the command needs the service's dependencies ({exc.name} is "
            "missing): pip install 'undistort[service]'"
        ) from exc
    module.register(sub)
    return parser


def _command_of(argv: Sequence[str]) -> str | None:
    """The command named in ``argv`` (its first argument that is not an option)."""
    return next((a for a in argv if not a.startswith("-")), None)


def main(argv: Sequence[str] | None = None) -> int:
    args_list = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(_command_of(args_list))
    args = parser.parse_args(args_list)
    from calib.errors import CalibError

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
