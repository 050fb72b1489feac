"""``/api/v1/sessions``: the training records — attempts, per-trainee summaries, CSV export, start and end."""

from __future__ import annotations

import time
from typing import Annotated

from fastapi import APIRouter, Depends, Path, Query
from fastapi.responses import Response

from app.api.auth import Principal
from app.api.deps import Ctx, ReadPrincipal, command
from app.api.errors import Conflict, Forbidden, NotFound
from app.api.models import AttemptEnd, AttemptStart, UserName
from app.api.records import AttemptRecord, TraineeSummary
from app.reports.learning_curve import learning_curve_png

router = APIRouter(prefix="/sessions", tags=["sessions"])
Trainee = Annotated[UserName | None, Query(description="only this trainee's attempts")]
# SQLite integers are signed 64-bit: a larger id is no attempt, and must be a 422, not an OverflowError (500)
AttemptId = Annotated[int, Path(ge=1, le=2**63 - 1, description="attempt id")]


@router.get("/attempts")
def list_attempts(
    ctx: Ctx, _who: ReadPrincipal, trainee: Trainee = None, limit: Annotated[int, Query(ge=1, le=10_000)] = 200
) -> list[AttemptRecord]:
    return ctx.db.attempts(trainee=trainee, limit=limit)


@router.get("/export.csv", response_class=Response)
def export_csv(ctx: Ctx, _who: ReadPrincipal, trainee: Trainee = None) -> Response:
    return Response(
        ctx.db.csv(trainee=trainee),
        media_type="text/csv; charset=utf-8",
        headers={"Content-Disposition": 'attachment; filename="needleguide-attempts.csv"'},
    )


@router.get(
    "/learning-curve.png",
    response_class=Response,
    responses={200: {"content": {"image/png": {}}, "description": "time to grasp, cost ratio, residual per attempt"}},
)
def learning_curve(ctx: Ctx, who: ReadPrincipal, trainee: Trainee = None) -> Response:
    """Per trainee, every attempt in order: time to grasp, H(z)/H(z*), residual. A trainee sees only their own."""
    if who.role == "trainee":
        if trainee is not None and trainee != who.user:
            raise Forbidden("a trainee sees only their own learning curve")
        trainee = who.user
    records = ctx.db.attempts(trainee=trainee, limit=10_000)
    title = f"Learning curve of {trainee}" if trainee else "Learning curve, every trainee"
    return Response(learning_curve_png(records, title=title), media_type="image/png")


@router.get("/trainees")
def trainees(ctx: Ctx, _who: ReadPrincipal) -> list[TraineeSummary]:
    return ctx.db.summaries()


@router.get("/attempts/{attempt_id}")
def get_attempt(attempt_id: AttemptId, ctx: Ctx, _who: ReadPrincipal) -> AttemptRecord:
    try:
        return ctx.db.get(attempt_id)
    except KeyError:
        raise NotFound(f"no attempt {attempt_id}") from None


@router.post("/attempts", status_code=201)
def start_attempt(
    body: AttemptStart, ctx: Ctx, who: Annotated[Principal, Depends(command("record_attempt"))]
) -> AttemptRecord:
    trainee = body.trainee or who.user
    if who.role == "trainee" and trainee != who.user:
        raise Forbidden("a trainee starts attempts only for themself")
    return ctx.attempts.start(trainee)


@router.post("/attempts/{attempt_id}/end")
def end_attempt(
    attempt_id: AttemptId,
    body: AttemptEnd,
    ctx: Ctx,
    who: Annotated[Principal, Depends(command("record_attempt"))],
) -> AttemptRecord:
    attempt = get_attempt(attempt_id, ctx, who)
    if who.role == "trainee" and attempt.trainee != who.user:
        raise Forbidden("a trainee ends only their own attempts")
    if attempt.status not in ("open", "grasped"):
        raise Conflict(f"attempt {attempt_id} is already {attempt.status}")
    return ctx.db.update(attempt_id, status=body.status, ended_at=time.time())
