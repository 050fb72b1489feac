"""``POST /api/v1/grasp/accept`` (trainee, supervisor): close the jaws, wait for the grasp taken.

The front door sends ``needleguide/command/accept_grasp`` and returns the grasp service's verdict
(``needleguide/grasp/taken``); with ``wait_stitch`` it also waits for the stitch outcome of an accepted
grasp. A trainee's accept starts an attempt if none is open; the record is written from the bus events.
"""

from __future__ import annotations

import time
from typing import Annotated

from fastapi import APIRouter, Depends, Query

from app.api.auth import Principal
from app.api.deps import Ctx, command
from app.api.errors import ServiceUnavailable, UpstreamTimeout
from app.api.models import AcceptResult
from app.bus.schemas import AcceptGrasp

router = APIRouter(prefix="/grasp", tags=["grasp"])


@router.post("/accept")
def accept(
    ctx: Ctx,
    who: Annotated[Principal, Depends(command("accept_grasp"))],
    wait_stitch: Annotated[bool, Query(description="also wait for the stitch outcome")] = False,
) -> AcceptResult:
    bus = ctx.bus
    if "grasp" not in bus.alive():
        raise ServiceUnavailable("the grasp service is not on the bus")
    attempt = ctx.attempts.ensure(who.user)
    taken_seq, outcome_seq = bus.seq(bus.taken), bus.seq(bus.outcome)
    if not bus.send("accept_grasp", AcceptGrasp(stamp=time.time())):
        raise ServiceUnavailable("the grasp service does not subscribe to accept_grasp")
    taken = bus.wait_after(bus.taken, taken_seq, ctx.api.accept_timeout_s)
    if taken is None:
        raise UpstreamTimeout(f"no grasp taken within {ctx.api.accept_timeout_s:g} s")
    outcome = None
    if wait_stitch and taken.accepted:
        # A "Run stitch" preview may come in between: only the stitch of an accepted grasp answers this.
        outcome = bus.wait_after(bus.outcome, outcome_seq, ctx.api.stitch_timeout_s, lambda o: o.kind == "accepted")
        if outcome is None:
            raise UpstreamTimeout(f"no stitch outcome within {ctx.api.stitch_timeout_s:g} s")
    return AcceptResult(
        attempt_id=attempt.id,
        grasp=taken.model_dump(mode="json"),
        stitch=None if outcome is None else outcome.model_dump(mode="json"),
    )
