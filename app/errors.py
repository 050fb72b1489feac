"""Typed errors shared by every room. Bad input raises one of these, never ``assert``."""

from __future__ import annotations

__all__ = ["DescriptionError", "InvalidGraspError", "NeedleGuideError", "UnknownNameError"]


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
