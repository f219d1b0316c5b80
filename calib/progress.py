"""Progress callbacks: how long work tells its caller how far it has got."""

from __future__ import annotations

from collections.abc import Callable

#: Called with the stage's name (``"detect left01.jpg"``, ``"fit piecewise"``) and the
#: fraction of the work done, in [0, 1]; the CLI prints it, a job stores it.
Progress = Callable[[str, float], None]

__all__ = ["Progress"]
