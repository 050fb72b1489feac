"""Typed errors of the guidance room; each message says what was wrong and what is allowed."""

from __future__ import annotations

from app.errors import NeedleGuideError

__all__ = ["GraspRefused", "InvalidGain", "InvalidGuidanceInput", "InvalidLimit", "InvalidTeleoperationInput"]


class InvalidGain(NeedleGuideError, ValueError):
    """An impedance gain (M_m, K_p, K_d of eqs. 20–22) is malformed, out of bounds or unsafe."""


class InvalidLimit(NeedleGuideError, ValueError):
    """A safety limit (cap, rate, age) or an energy-tank setting is not positive and finite."""


class InvalidGuidanceInput(NeedleGuideError, ValueError):
    """A guidance input has the wrong shape or names an unknown axis or mode."""


class InvalidTeleoperationInput(NeedleGuideError, ValueError):
    """A teleoperation input or setting (pose, gripper angle, scale, jaw map) is malformed."""


class GraspRefused(NeedleGuideError):
    """The jaws closed too far from the needle's grasp manifold to count as a grasp (capture tolerance)."""
