"""The pages of ``web/``: the landing page (views per role) and the session history, token-protected.

``/?token=...`` (the sign-in link) sets an HttpOnly, SameSite=Strict cookie and redirects to the same page
without the token, so it leaves the address bar and the history. Pages are filled on the server with every
value HTML-escaped; they run no script.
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


@router.get("/", response_class=HTMLResponse)
def landing(request: Request, ctx: Ctx) -> Response:
    if (redirect := sign_in_redirect(request, ctx)) is not None:
        return redirect
    who = _page_principal(request)
    views = "\n".join(
        f'<li><a href="{html.escape(href)}">{html.escape(title)}</a> — {html.escape(text)}</li>'
        for title, href, text in VIEWS[who.role]
    )
    body = _template(ctx, "index.html").substitute(
        user=html.escape(who.user), role=html.escape(who.role), views=views, scenario=html.escape(ctx.scenario)
    )
    return HTMLResponse(body)


@router.get("/sessions", response_class=HTMLResponse)
def session_history(request: Request, ctx: Ctx) -> Response:
    if (redirect := sign_in_redirect(request, ctx)) is not None:
        return redirect
    who = _page_principal(request)
    trainee = who.user if who.role == "trainee" else None
    records = ctx.db.attempts(trainee=trainee, limit=500)
    head = "".join(f"<th>{html.escape(title)}</th>" for _, title in _COLUMNS)
    rows = "\n".join("<tr>" + "".join(f"<td>{_cell(r, name)}</td>" for name, _ in _COLUMNS) + "</tr>" for r in records)
    only = f"?trainee={html.escape(trainee)}" if trainee else ""
    body = _template(ctx, "sessions.html").substitute(
        user=html.escape(who.user),
        role=html.escape(who.role),
        head=head,
        rows=rows,
        csv="/api/v1/sessions/export.csv" + only,
        curve="/api/v1/sessions/learning-curve.png" + only,
        count=len(records),
    )
    return HTMLResponse(body)


@router.get("/docs", response_class=HTMLResponse)
def docs(_who: Annotated[Principal, Depends(_page_principal)]) -> Response:
    return get_swagger_ui_html(openapi_url="/openapi.json", title="NeedleGuide API")


@router.get("/openapi.json")
def openapi(request: Request, _who: Annotated[Principal, Depends(_page_principal)]) -> JSONResponse:
    return JSONResponse(request.app.openapi())


__all__ = ["router", "sign_in_redirect"]
