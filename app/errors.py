"""Typed errors shared by every room. Bad input raises one of these, never ``assert``."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Collection

__all__ = ["DescriptionError", "InvalidGraspError", "NeedleGuideError", "UnknownNameError", "require_positive_fields"]


class NeedleGuideError(Exception):
    """Base class of every error NeedleGuide raises on purpose."""


class DescriptionError(NeedleGuideError):
    """A robot, needle or scenario description is malformed: names the file, the field and the problem."""

    def __init__(self, source: str, field: str, problem: str) -> None:
        self.source = source
        self.field = field
        self.problem = problem
        super().__init__(f"{source}: field '{field}': {problem}")


class UnknownNameError(NeedleGuideError, KeyError):
    """A preset (robot, needle, scenario, limit profile) was asked for by a name that does not exist."""

    def __init__(self, kind: str, name: str, known: list[str]) -> None:
        self.kind = kind
        self.name = name
        self.known = known
        super().__init__(f"unknown {kind} '{name}'; known: {', '.join(sorted(known))}")

    def __str__(self) -> str:  # KeyError would otherwise quote the message
        return str(self.args[0])


class InvalidGraspError(NeedleGuideError, ValueError):
    """A grasp parameter z = [n, alpha] is NaN or outside the manifold's box (eq. 12)."""


def require_positive_fields(
    instance: object, error: type[NeedleGuideError], *, what: str = "", zero_allowed: Collection[str] = ()
) -> None:
    """Raise ``error`` naming the first field of a dataclass that is not a finite number > 0
    (>= 0 for the fields in ``zero_allowed``); used by parameter sets in their ``__post_init__``."""
    for field in dataclasses.fields(instance):  # type: ignore[arg-type]
        value = getattr(instance, field.name)
        finite = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
        if not finite or value < 0.0 or (value == 0.0 and field.name not in zero_allowed):
            allowed = "non-negative" if field.name in zero_allowed else "positive"
            raise error(f"{what}{field.name} = {value!r}: must be a {allowed}, finite number")
