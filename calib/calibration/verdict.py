"""A fit's verdict: ``pass``, ``warn`` or ``fail`` with the named reasons behind it.

The result types of the quality gate (:mod:`calib.calibration.gate`), apart from its
engine so that readers of results never import it.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

PASS, WARN, FAIL = "pass", "warn", "fail"


_RANK = {PASS: 0, WARN: 1, FAIL: 2}


@dataclass(frozen=True)
class Reason:
    """One finding: the check's name, its level, the measured value and the threshold."""

    check: str
    level: str
    value: float | None
    threshold: float | None
    message: str

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass(frozen=True)
class Verdict:
    """``status`` is the worst level among the reasons (``pass`` when there are none)."""

    status: str
    reasons: tuple[Reason, ...] = ()

    @property
    def failures(self) -> tuple[Reason, ...]:
        return tuple(r for r in self.reasons if r.level == FAIL)

    def summary(self) -> str:
        """One line: the status, then each level's findings once, failures first.

        Example:
            >>> Verdict.of([Reason("skew", WARN, 0.02, 0.01, "|gamma| / alpha 0.02 > 0.01"),
            ...             Reason("rms", FAIL, 3.0, 2.0, "RMS 3 > 2")]).summary()
            'fail: RMS 3 > 2 [rms]; warn: |gamma| / alpha 0.02 > 0.01 [skew]'
        """
        parts = []
        for level in (FAIL, WARN):
            found = [f"{r.message} [{r.check}]" for r in self.reasons if r.level == level]
            if found:
                parts.append(f"{level}: " + "; ".join(found))
        return "; ".join(parts) or self.status

    def to_dict(self) -> dict[str, Any]:
        return {"status": self.status, "reasons": [r.to_dict() for r in self.reasons]}

    @classmethod
    def of(cls, reasons: Iterable[Reason]) -> Verdict:
        """The verdict of these reasons: the worst of their levels, ``pass`` for none."""
        found = tuple(reasons)
        return cls(max((r.level for r in found), key=_RANK.__getitem__, default=PASS), found)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Verdict:
        return cls(str(data["status"]), tuple(Reason(**r) for r in data.get("reasons", ())))
