"""The quality gate: a verdict (pass / warn / fail) with named reasons for every fit.

Placeholder types only in this commit; the checks follow.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

PASS, WARN, FAIL = "pass", "warn", "fail"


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

    def to_dict(self) -> dict[str, Any]:
        return {"status": self.status, "reasons": [r.to_dict() for r in self.reasons]}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Verdict:
        return cls(str(data["status"]), tuple(Reason(**r) for r in data.get("reasons", ())))
