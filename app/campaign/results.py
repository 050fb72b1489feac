"""What a campaign item returns: measured figures, named checks, and notes on what was not measured."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

__all__ = ["Figure", "ItemResult"]

Figure = float | int | str | bool | None | list[Any] | dict[str, Any]


@dataclass
class ItemResult:
    """One item of the campaign: ``figures`` are measurements (units in the name), ``checks`` the
    properties the item demands (True = holds); ``passed`` is true when every check holds."""

    name: str
    figures: dict[str, Figure] = field(default_factory=dict)
    checks: dict[str, bool] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return bool(self.checks) and all(self.checks.values())

    @property
    def failed_checks(self) -> list[str]:
        return [name for name, ok in self.checks.items() if not ok]

    def check(self, name: str, ok: bool) -> bool:
        self.checks[name] = bool(ok)
        return bool(ok)

    def as_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "passed": self.passed,
            "failed_checks": self.failed_checks,
            "checks": dict(self.checks),
            "figures": dict(self.figures),
            "notes": list(self.notes),
        }
