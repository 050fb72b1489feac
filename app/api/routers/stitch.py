"""``/api/v1/stitch``: the newest stitch outcome, and "Run stitch" (a preview of the stitch from a grasp z).

``GET`` returns the newest ``needleguide/stitch/outcome``, of an accepted grasp or a preview (its ``kind``
says which). ``POST /run`` (trainee, supervisor) sends ``needleguide/command/run_stitch`` with a fresh
request id and waits, at most :data:`RUN_STITCH_TIMEOUT_S` (or the front door's ``stitch_timeout_s`` if
shorter), for the grasp service's answer with that id: the preview outcome, or its refusal. A preview is
never recorded as an attempt's outcome (:meth:`app.api.attempts.AttemptTracker.on_outcome`).
"""

from __future__ import annotations

import time
import uuid
from typing import Annotated, Any

from fastapi import APIRouter, Body, Depends
from pydantic import BaseModel, ConfigDict, Field

from app.api.auth import Principal
from app.api.deps import Ctx, ReadPrincipal, command
from app.api.errors import Conflict, ServiceUnavailable, Unprocessable, UpstreamTimeout
from app.bus.schemas import RunStitch, StitchOutcome, StitchRefused

__all__ = ["RUN_STITCH_TIMEOUT_S", "RunStitchIn", "RunStitchResult", "router"]

RUN_STITCH_TIMEOUT_S = 10.0  # [s] a preview is 0.1 s of CLIK, seen at up to 3 s on the loaded 2-core machine

router = APIRouter(prefix="/stitch", tags=["stitch"])


class RunStitchIn(BaseModel):
    """The grasp to play the stitch from; none (or no body) plays it from the optimiser's current z*."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)

    z: (
        Annotated[
            list[float],
            Field(min_length=2, max_length=2, description="[n, alpha]: arc fraction [-], grasp angle [rad] (eq. 5)"),
        ]
        | None
    ) = None


class RunStitchResult(BaseModel):
    request_id: str
    outcome: dict[str, Any]  # a StitchOutcome of kind "preview" (see docs/bus.md)


_ERRORS: dict[int | str, dict[str, Any]] = {
    403: {"description": "an observer's token, or a page of another origin"},
    409: {"description": "no z given and the optimiser has no feasible z* yet"},
    422: {"description": "z is not two finite numbers, or lies outside the grasp box (n in the usable range, alpha)"},
    429: {"description": "this token's command rate is exceeded"},
    503: {"description": "the grasp service is not on the bus, is busy with other previews, or failed"},
    504: {"description": "the grasp service did not answer in time"},
}


@router.get("", summary="The newest stitch outcome (an accepted grasp's or a preview)")
def last_outcome(ctx: Ctx, _who: ReadPrincipal) -> dict[str, Any]:
    latest = ctx.bus.latest(ctx.bus.outcome)
    return {"outcome": None if latest is None else latest.message.model_dump(mode="json")}


@router.post(
    "/run",
    summary="Run stitch: play the post-grasp stitch from z (default z*) and flag limit contact and speed",
    description=(
        "Sends `needleguide/command/run_stitch` and returns the grasp service's preview outcome: "
        "`joint_limit_hit` (joint-limit contact; `min_limit_margin_joint` is where), `near_singular` (a revolute "
        "joint faster than its dVRK maximum: `near_singular_joint`, `near_singular_speed_rad_s`, "
        "`near_singular_limit_rad_s`), `min_limit_margin`, `peak_joint_speed_rad_s` and the 101-sample `trace`. "
        "Nothing is grasped and nothing is recorded as an attempt. Trainee and supervisor; rate-limited."
    ),
    responses=_ERRORS,
)
def run_stitch(
    ctx: Ctx,
    _who: Annotated[Principal, Depends(command("run_stitch"))],
    body: Annotated[RunStitchIn | None, Body()] = None,
) -> RunStitchResult:
    bus = ctx.bus
    if "grasp" not in bus.alive():
        raise ServiceUnavailable("the grasp service is not on the bus")
    request_id = uuid.uuid4().hex
    z = None if body is None or body.z is None else (body.z[0], body.z[1])
    outcome_seq, refused_seq = bus.seq(bus.outcome), bus.seq(bus.refused)
    if not bus.send("run_stitch", RunStitch(stamp=time.time(), request_id=request_id, z=z)):
        raise ServiceUnavailable("the grasp service does not subscribe to run_stitch")
    timeout_s = min(RUN_STITCH_TIMEOUT_S, ctx.api.stitch_timeout_s)
    answer = bus.wait_first(
        [
            (bus.outcome, outcome_seq, lambda m: m.request_id == request_id),
            (bus.refused, refused_seq, lambda m: m.request_id == request_id),
        ],
        timeout_s,
    )
    if answer is None:
        raise UpstreamTimeout(f"no stitch preview from the grasp service within {timeout_s:g} s")
    _, message = answer
    if isinstance(message, StitchRefused):
        text = f"the grasp service refused the stitch: {message.reason}"
        if message.code == "invalid_z":
            raise Unprocessable(text)
        if message.code == "no_optimum":
            raise Conflict(text)
        raise ServiceUnavailable(text)
    outcome: StitchOutcome = message
    return RunStitchResult(request_id=request_id, outcome=outcome.model_dump(mode="json"))
