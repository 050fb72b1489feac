"""One router per resource of ``/api/v1`` (and the pages of ``web/``, and the proxied 3D view ``/view/``)."""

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
    view,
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
    "view",
]
