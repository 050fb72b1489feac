"""The 3D dashboard's process (``needleguide service dashboard``); the scene itself is :mod:`app.dashboard`."""

from app.dashboard.service import main

__all__ = ["main"]
