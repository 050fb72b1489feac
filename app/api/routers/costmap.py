"""``/api/v1/costmap``: H(n, alpha) of a scenario over a grid, as JSON or PNG (computed once, then cached)."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Query
from fastapi.responses import Response

from app.api.deps import Ctx, ReadPrincipal
from app.api.errors import Unprocessable
from app.api.models import ScenarioName

router = APIRouter(prefix="/costmap", tags=["costmap"])
Grid = Annotated[int, Query(ge=2, le=256, description="cells per side")]
ScenarioQuery = Annotated[ScenarioName | None, Query(description="default: the current scenario")]


def _args(ctx: Ctx, scenario: str | None, grid: int) -> tuple[str, int]:
    if grid > ctx.api.costmap_max_grid:
        raise Unprocessable(f"grid {grid} is above the limit {ctx.api.costmap_max_grid}")
    return scenario or ctx.scenario, grid


@router.get("")
def costmap_json(ctx: Ctx, _who: ReadPrincipal, scenario: ScenarioQuery = None, grid: Grid = 32) -> dict[str, Any]:
    return ctx.costmaps.json(*_args(ctx, scenario, grid))


@router.get(".png", response_class=Response)
def costmap_png(ctx: Ctx, _who: ReadPrincipal, scenario: ScenarioQuery = None, grid: Grid = 32) -> Response:
    return Response(ctx.costmaps.png(*_args(ctx, scenario, grid)), media_type="image/png")
