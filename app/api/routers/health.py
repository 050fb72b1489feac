"""``GET /api/v1/health``: no token needed; says only that the front door runs and whether its bus session is open."""

from __future__ import annotations

from fastapi import APIRouter

from app.api.deps import Ctx

router = APIRouter(prefix="/health", tags=["health"])


@router.get("")
def health(ctx: Ctx) -> dict[str, object]:
    return {"status": "ok", "bus": ctx.bus.session is not None and not ctx.bus.session.is_closed()}
