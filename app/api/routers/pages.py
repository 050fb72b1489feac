"""The pages of ``web/``: the landing page (views per role) and the session history, token-protected.

``/?token=...`` (the sign-in link) sets an HttpOnly, SameSite=Strict cookie and redirects to the same page
without the token, so it leaves the address bar and the history. A browser without a valid token gets the
sign-in page instead (status 401: what the links are, and a form that sends a pasted token the way the link
does); a client that does not ask for HTML gets the JSON 401 of every other endpoint. Pages are filled on the
server with every value HTML-escaped; they run no script.
"""

from __future__ import annotations

import html
import string
from datetime import UTC, datetime
from pathlib import Path
from typing import Annotated
from urllib.parse import urlencode

from fastapi import APIRouter, Depends, Request
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import HTMLResponse, JSONResponse, RedirectResponse, Response

from app.api.auth import COOKIE_NAME, Principal, authenticate
from app.api.context import ApiContext
from app.api.deps import Ctx, context
from app.api.errors import Unauthorized
from app.api.proxy import VIEW_PREFIX
from app.api.records import AttemptRecord

router = APIRouter(tags=["pages"], include_in_schema=False)

VIEWS = {  # role -> (title, href, what it is for)
    "trainee": [
        ("3D guidance view", f"{VIEW_PREFIX}/", "drive the simulated master, feel the pull, accept the grasp"),
        ("Cost map", "/api/v1/costmap.png", "H(n, alpha) of the current scenario"),
        ("My sessions", "/sessions", "your attempts, with CSV export"),
    ],
    "supervisor": [
        ("3D guidance view", f"{VIEW_PREFIX}/", "the live scene, gains and scenario controls"),
        ("Session history", "/sessions", "every trainee's attempts, with CSV export"),
        ("API documentation", "/docs", "every endpoint of /api/v1"),
    ],
    "observer": [
        ("3D guidance view", f"{VIEW_PREFIX}/", "watch the live scene (read only)"),
        ("Session history", "/sessions", "every trainee's attempts"),
    ],
}
_COLUMNS = (
    ("id", "#"),
    ("trainee", "trainee"),
    ("scenario", "scenario"),
    ("status", "status"),
    ("started_at", "started"),
    ("time_to_grasp_s", "time to grasp [s]"),
    ("cost_ratio", "H(z)/H(z*)"),
    ("position_residual_mm", "residual [mm]"),
    ("stitch_success", "stitch ok"),
    ("joint_limit_hit", "limit contact"),
    ("min_limit_margin", "min limit margin [of range]"),
    ("min_limit_margin_joint", "on joint"),
    ("peak_joint_speed_rad_s", "peak joint speed [rad/s]"),
    ("peak_joint_speed_joint", "on joint"),
    ("peak_tracking_error_m", "peak tracking error [m]"),
)


def _page_principal(request: Request) -> Principal:
    return authenticate(request, context(request).tokens)


def _template(ctx: ApiContext, name: str) -> string.Template:
    path: Path = ctx.api.web_dir / name
    return string.Template(path.read_text(encoding="utf-8"))


def _cell(record: AttemptRecord, name: str) -> str:
    value = getattr(record, name)
    if value is None:
        return ""
    if name == "started_at":
        return datetime.fromtimestamp(value, UTC).strftime("%Y-%m-%d %H:%M:%S UTC")
    if isinstance(value, float):
        return f"{value:.3g}"
    return html.escape(str(value))


def _stitch_clear(record: AttemptRecord) -> bool:
    """The stitch from this grasp went through without touching a joint limit: no re-grasp needed."""
    return record.stitch_success is True and record.joint_limit_hit is False


def _seconds(value: float | None) -> str:
    return "" if value is None else f"{value:.1f}"


def progress_rows(records: list[AttemptRecord]) -> list[tuple[str, int, int, int, str, str, str]]:
    """Per trainee (most attempts first): attempts, grasped, stitches with no re-grasp, and the time to grasp
    [s] of the first grasp, the latest and the best."""
    by_trainee: dict[str, list[AttemptRecord]] = {}
    for record in sorted(records, key=lambda r: r.started_at):
        by_trainee.setdefault(record.trainee, []).append(record)
    rows = []
    for trainee, own in sorted(by_trainee.items(), key=lambda item: (-len(item[1]), item[0])):
        times = [r.time_to_grasp_s for r in own if r.time_to_grasp_s is not None]
        rows.append(
            (
                trainee,
                len(own),
                sum(r.grasped_at is not None for r in own),
                sum(_stitch_clear(r) for r in own),
                _seconds(times[0] if times else None),
                _seconds(times[-1] if times else None),
                _seconds(min(times) if times else None),
            )
        )
    return rows


_PROGRESS_HEAD = (
    "trainee",
    "attempts",
    "grasped",
    "stitches with no re-grasp",
    "first time to grasp [s]",
    "latest [s]",
    "best [s]",
)


def _progress(records: list[AttemptRecord], *, own: bool) -> str:
    """The progress table on top of the history page (the trainee's own row, or one row per trainee)."""
    if not records:
        return '<p class="empty">No attempts yet: they appear here after the first grasp in the 3D view.</p>'
    head = "".join(f"<th>{html.escape(title)}</th>" for title in _PROGRESS_HEAD)
    body = "\n".join(
        "<tr>" + "".join(f"<td>{html.escape(str(value))}</td>" for value in row) + "</tr>"
        for row in progress_rows(records)
    )
    title = "Your progress" if own else "Progress per trainee"
    table = f'<table class="progress">\n<thead><tr>{head}</tr></thead>\n<tbody>\n{body}\n</tbody>\n</table>'
    return f"<h2>{title}</h2>\n{table}"


def _curve(records: list[AttemptRecord], src: str) -> str:
    """The learning curve's figure, only once there is something to plot."""
    if not records:
        return ""
    alt = "Learning curve: time to grasp, cost ratio and residual per attempt"
    caption = "Learning curve: each attempt in order, per trainee."
    return (
        f'<figure><img src="{html.escape(src)}" alt="{alt}" width="900" height="700">'
        f"<figcaption>{caption}</figcaption></figure>"
    )


def sign_in_redirect(request: Request, ctx: ApiContext) -> Response | None:
    """A redirect that stores the sign-in link's token in a cookie, or None if there is none to store.

    The redirect goes to the same path with the rest of the query (the 3D view's page reads its own options there).
    """
    token = request.query_params.get("token")
    if token is None:
        return None
    authenticate(request, ctx.tokens, query_allowed=True)  # 401 for a bad link, before any cookie is set
    rest = urlencode([(k, v) for k, v in request.query_params.multi_items() if k != "token"])
    response = RedirectResponse(request.url.path + (f"?{rest}" if rest else ""), status_code=303)
    response.set_cookie(COOKIE_NAME, token, httponly=True, samesite="strict", path="/")
    return response


def _wants_html(request: Request) -> bool:
    """A browser navigating (its Accept names text/html), not an API client (``*/*`` or application/json)."""
    return "text/html" in request.headers.get("accept", "").lower()


def sign_in_page(request: Request, ctx: ApiContext, problem: str | None) -> HTMLResponse:
    """The sign-in page (401): what the sign-in links are and where to paste a token; ``problem`` said on top."""
    said = f'<p class="problem">{html.escape(problem)}</p>' if problem else ""
    body = _template(ctx, "signin.html").substitute(
        problem=said, action=html.escape(request.url.path), base=html.escape(str(request.base_url))
    )
    return HTMLResponse(body, status_code=401, headers={"WWW-Authenticate": "Bearer"})


def _visitor(request: Request, ctx: ApiContext) -> Principal | Response:
    """Who is at a page, or what to answer instead: the sign-in link's redirect, or the sign-in page for a browser
    without a valid token (a client that does not ask for HTML gets the :class:`Unauthorized` JSON)."""
    try:
        if (redirect := sign_in_redirect(request, ctx)) is not None:
            return redirect
        return _page_principal(request)
    except Unauthorized as exc:
        if not _wants_html(request):
            raise
        sent = "token" in request.query_params or COOKIE_NAME in request.cookies or "authorization" in request.headers
        problem = (
            f"{exc.message}: each start of needleguide up makes new tokens; use a link or token from the latest one."
            if sent
            else None
        )
        return sign_in_page(request, ctx, problem)


def _optimiser_status(ctx: ApiContext) -> str:
    """One line on the optimiser: what the landing page is waiting for, or the best grasp it found."""
    latest = ctx.bus.latest(ctx.bus.optimum)
    if latest is None:
        return "Waiting for the optimiser's first optimum: it solves the scenario seconds after the start."
    optimum = latest.message
    if optimum.z_star is None:
        return "The optimiser found no feasible grasp for this scenario."
    n, alpha = optimum.z_star
    where = "n: 0 at the tail, 1 at the tip; alpha: the angle about the needle [rad]"
    return f"Best grasp found: z* = [{n:.3f}, {alpha:.3f}] ({where})."


@router.get("/", response_class=HTMLResponse)
def landing(request: Request, ctx: Ctx) -> Response:
    who = _visitor(request, ctx)
    if isinstance(who, Response):
        return who
    views = "\n".join(
        f'<li><a href="{html.escape(href)}">{html.escape(title)}</a> — {html.escape(text)}</li>'
        for title, href, text in VIEWS[who.role]
    )
    body = _template(ctx, "index.html").substitute(
        user=html.escape(who.user),
        role=html.escape(who.role),
        views=views,
        scenario=html.escape(ctx.scenario),
        optimiser=html.escape(_optimiser_status(ctx)),
    )
    return HTMLResponse(body)


@router.get("/sessions", response_class=HTMLResponse)
def session_history(request: Request, ctx: Ctx) -> Response:
    who = _visitor(request, ctx)
    if isinstance(who, Response):
        return who
    trainee = who.user if who.role == "trainee" else None
    records = ctx.db.attempts(trainee=trainee, limit=500)
    head = "".join(f"<th>{html.escape(title)}</th>" for _, title in _COLUMNS)
    rows = "\n".join("<tr>" + "".join(f"<td>{_cell(r, name)}</td>" for name, _ in _COLUMNS) + "</tr>" for r in records)
    only = f"?trainee={trainee}" if trainee else ""
    body = _template(ctx, "sessions.html").substitute(
        user=html.escape(who.user),
        role=html.escape(who.role),
        progress=_progress(records, own=trainee is not None),
        head=head,
        rows=rows,
        csv=html.escape("/api/v1/sessions/export.csv" + only),
        curve=_curve(records, "/api/v1/sessions/learning-curve.png" + only),
        count=len(records),
    )
    return HTMLResponse(body)


@router.get("/docs", response_class=HTMLResponse)
def docs(_who: Annotated[Principal, Depends(_page_principal)]) -> Response:
    return get_swagger_ui_html(openapi_url="/openapi.json", title="NeedleGuide API")


@router.get("/openapi.json")
def openapi(request: Request, _who: Annotated[Principal, Depends(_page_principal)]) -> JSONResponse:
    return JSONResponse(request.app.openapi())


__all__ = ["router", "sign_in_page", "sign_in_redirect"]
