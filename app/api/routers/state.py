"""``GET /api/v1/state``: the newest optimum, guidance state, grasp taken, stitch outcome and who is alive."""

from __future__ import annotations

import time
from typing import Any

from fastapi import APIRouter

from app.api.busview import Stamped
from app.api.deps import Ctx, ReadPrincipal
from app.bus.keys import SERVICE_NAMES

router = APIRouter(prefix="/state", tags=["state"])


def _entry(item: Stamped[Any] | None, now: float) -> dict[str, Any] | None:
    if item is None:
        return None
    return {"message": item.message.model_dump(mode="json"), "age_s": round(now - item.arrival_s, 4)}


@router.get("")
def state(ctx: Ctx, _who: ReadPrincipal) -> dict[str, Any]:
    bus, now = ctx.bus, time.monotonic()
    alive = bus.alive()
    return {
        "scenario": ctx.scenario,
        "optimum": _entry(bus.latest(bus.optimum), now),
        "guidance": _entry(bus.latest(bus.guidance), now),
        "grasp_taken": _entry(bus.latest(bus.taken), now),
        "stitch_outcome": _entry(bus.latest(bus.outcome), now),
        "services": {name: name in alive for name in SERVICE_NAMES},
        "interrupted_at_start": ctx.interrupted_at_start,
    }
