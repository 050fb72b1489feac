"""One router per resource of ``/api/v1`` (and the pages of ``web/``)."""

from app.api.routers import (
    costmap,
    gains,
    grasp,
    health,
    pages,
    recordings,
    scenarios,
    sessions,
    state,
    stitch,
)

__all__ = [
    "costmap",
    "gains",
    "grasp",
    "health",
    "pages",
    "recordings",
    "scenarios",
    "sessions",
    "state",
    "stitch",
]
