"""``GET /api/v1/stitch``: the newest stitch outcome (the grasp service runs the stitch on every accepted grasp)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from app.api.deps import Ctx, ReadPrincipal

router = APIRouter(prefix="/stitch", tags=["stitch"])


@router.get("")
def last_outcome(ctx: Ctx, _who: ReadPrincipal) -> dict[str, Any]:
    latest = ctx.bus.latest(ctx.bus.outcome)
    return {"outcome": None if latest is None else latest.message.model_dump(mode="json")}
