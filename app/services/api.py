"""The front door's process (``needleguide service api``); the app itself is :mod:`app.api`."""

from app.api.service import main

__all__ = ["main"]
