"""``/api/v1/scenarios``: the presets (any role) and switching the scenario (``set_scenario``: supervisor)."""

from __future__ import annotations

import time
from typing import Annotated, Any

from fastapi import APIRouter, Depends

from app.api.auth import Principal
from app.api.deps import Ctx, ReadPrincipal, command
from app.api.errors import ServiceUnavailable, Unprocessable
from app.api.models import ScenarioChoice, ScenarioSwitched
from app.bus.schemas import Scenario

router = APIRouter(prefix="/scenarios", tags=["scenarios"])
POLL_S = 0.1


@router.get("")
def list_scenarios(ctx: Ctx, _who: ReadPrincipal) -> dict[str, Any]:
    from app.models import list_scenarios as presets

    items = [
        {"name": s.name, "description": s.description, "needle": s.needle, "samples": s.samples} for s in presets()
    ]
    return {"current": ctx.scenario, "scenarios": items}


@router.put("/current")
def switch(
    choice: ScenarioChoice, ctx: Ctx, _who: Annotated[Principal, Depends(command("set_scenario"))]
) -> ScenarioSwitched:
    from app.models import list_scenarios as presets

    known = sorted(s.name for s in presets())
    if choice.name not in known:
        raise Unprocessable(f"unknown scenario {choice.name!r}; known: {', '.join(known)}")
    if not ctx.bus.send("scenario", Scenario(stamp=time.time(), name=choice.name)):
        raise ServiceUnavailable("no service subscribes to scenario commands (is the system up?)")
    ctx.scenario = choice.name
    deadline = time.monotonic() + ctx.api.confirm_timeout_s
    while time.monotonic() < deadline:
        if ctx.bus.config_value("optimiser", "scenario", timeout_s=1.0) == choice.name:
            return ScenarioSwitched(scenario=choice.name, confirmed=True)
        time.sleep(POLL_S)
    return ScenarioSwitched(scenario=choice.name, confirmed=False)
