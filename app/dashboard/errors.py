"""Typed errors of the dashboard; each message says what was wrong and what is allowed."""

from __future__ import annotations

from app.errors import NeedleGuideError
from app.permissions import PermissionRefused

__all__ = ["DashboardError", "PermissionRefused"]


class DashboardError(NeedleGuideError, ValueError):
    """A value from a browser (or a setting of the dashboard) is malformed or out of range."""
