"""What the ``undistort`` subcommands share: how a command is declared and the ``AxB`` options."""

from __future__ import annotations

import argparse
import inspect
import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from calib.camera import parse_pair
from calib.errors import InvalidInputError

if TYPE_CHECKING:
    from calib.calibration import CalibrationResult, ModelComparison


def add_command(
    subparsers: Any,
    name: str,
    run: Callable[[argparse.Namespace], int],
) -> argparse.ArgumentParser:
    """A subcommand ``name`` that :func:`service.cli.main` runs with ``run(args)``.

    ``run``'s docstring says what the command does, once, where it runs: its first line
    is the command's line in ``undistort --help``, and the whole text its own ``--help``.
    """
    doc = inspect.getdoc(run) or ""
    parser: argparse.ArgumentParser = subparsers.add_parser(
        name, help=doc.split("\n", 1)[0], description=doc
    )
    parser.set_defaults(func=run)
    return parser


def parse_size(text: str, option: str = "--size") -> tuple[int, int]:
    """``"1920x1080"`` -> ``(1920, 1080)`` (also a ``--grid COLUMNSxROWS``).

    Raises:
        InvalidInputError: naming the option and the text when it is not two positive
            whole numbers joined by ``x`` (:func:`calib.camera.parse_pair`).
    """
    w, h = parse_pair(text, option, "WIDTHxHEIGHT, e.g. 1920x1080")
    if w <= 0 or h <= 0:
        raise InvalidInputError(f"{option} must be positive, got {text!r}")
    return w, h


def distinct_paths(paths: Sequence[str]) -> list[str]:
    """The image paths of a command, each file once (as the service wants distinct names).

    Raises:
        InvalidInputError: naming every file given more than once (``a.jpg`` and
            ``./a.jpg`` are one file): a copy would weigh its view twice.
    """
    given: dict[Path, list[str]] = {}
    for p in paths:
        given.setdefault(Path(p).resolve(), []).append(p)
    repeated = [f"{names[0]!r} {len(names)} times" for names in given.values() if len(names) > 1]
    if repeated:
        raise InvalidInputError(
            "each image must be given once (a copy weighs its view twice): " + ", ".join(repeated)
        )
    return list(paths)


def read_result(path: str) -> CalibrationResult | ModelComparison:
    """The full result a ``--result FILE`` names (``undistort calibrate --json > FILE``)."""
    from calib.calibration.results import result_from_dict

    try:
        data = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InvalidInputError(f"cannot read the result {path!r}: {exc}") from exc
    return result_from_dict(data)
