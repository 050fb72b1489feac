"""``/view/``: the 3D dashboard through the front door (the proxy itself is :mod:`app.api.proxy`).

HTTP: any valid token (header, ``?token=`` which becomes the cookie and is redirected away, or the cookie); 401
without one. Websocket: checked before the upgrade is accepted, and refused with an HTTP answer (the ASGI
websocket denial response; a server without it gets close code 1008 instead): no valid token 401, an Origin
that is missing or not one of ``ApiSettings.origins`` 403 (browsers always send Origin on a websocket, so a
missing one is not a browser of ours), the dashboard not running 502. Every refusal is logged and counted in
:attr:`ViewProxy.stats`.
"""

from __future__ import annotations

import logging

from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse, RedirectResponse, Response
from starlette.websockets import WebSocket

from app.api.auth import Principal, authenticate
from app.api.context import ApiContext
from app.api.deps import Ctx
from app.api.errors import ApiError, BadOrigin, Unauthorized
from app.api.proxy import VIEW_PREFIX, ViewProxy
from app.api.routers.pages import sign_in_redirect

__all__ = ["router"]

router = APIRouter(tags=["view"], include_in_schema=False)
_log = logging.getLogger("app.api.proxy")
POLICY_VIOLATION = 1008  # close code when the server cannot answer an upgrade with an HTTP status


def _proxy(request: Request | WebSocket) -> ViewProxy:
    proxy: ViewProxy = request.app.state.view_proxy
    return proxy


@router.get(VIEW_PREFIX)
def view_root(request: Request) -> Response:
    """``/view`` -> ``/view/`` (the page's relative addresses and its websocket address need the slash)."""
    query = request.url.query
    return RedirectResponse(f"{VIEW_PREFIX}/" + (f"?{query}" if query else ""), status_code=307)


@router.get(VIEW_PREFIX + "/{path:path}")
async def view_http(request: Request, path: str, ctx: Ctx) -> Response:
    """viser's page and files, for any signed-in role."""
    if (redirect := sign_in_redirect(request, ctx)) is not None:
        return redirect
    authenticate(request, ctx.tokens)
    return await _proxy(request).fetch(path, request.headers)


async def _refuse(ws: WebSocket, error: ApiError, reason: str) -> None:
    proxy = _proxy(ws)
    proxy.stats.refused[reason] += 1
    client = f"{ws.client.host}:{ws.client.port}" if ws.client else "?"
    _log.warning("view websocket from %s refused (%d): %s", client, error.status, error.message)
    if "websocket.http.response" in ws.scope.get("extensions", {}):
        headers = {"WWW-Authenticate": "Bearer"} if isinstance(error, Unauthorized) else None
        await ws.send_denial_response(JSONResponse({"detail": error.message}, error.status, headers=headers))
    else:
        await ws.close(POLICY_VIOLATION, error.message[:120])


def _check(ws: WebSocket, ctx: ApiContext) -> Principal | tuple[ApiError, str]:
    """The principal of an upgrade request, or the error to refuse it with and the reason to count."""
    try:
        principal = authenticate(ws, ctx.tokens)
    except Unauthorized as exc:
        return exc, "token"
    origin = ws.headers.get("origin")
    if origin is None:
        return BadOrigin("a websocket to the 3D view must carry the Origin of the front door"), "origin"
    if origin not in ctx.api.origins:
        return BadOrigin(f"origin {origin[:100]!r} may not open the 3D view"), "origin"
    return principal


async def _view_websocket(ws: WebSocket, path: str) -> None:
    ctx: ApiContext = ws.app.state.ctx
    checked = _check(ws, ctx)
    if not isinstance(checked, Principal):
        await _refuse(ws, *checked)
        return
    principal = checked
    proxy = _proxy(ws)
    try:
        upstream = await proxy.open_upstream(
            path, role=principal.role, user=principal.user, subprotocols=list(ws.scope.get("subprotocols", []))
        )
    except ApiError as exc:
        await _refuse(ws, exc, "dashboard")
        return
    try:
        await ws.accept(subprotocol=upstream.subprotocol)
    except BaseException:
        await upstream.close()
        raise
    _log.info("view websocket opened for %s (%s)", principal.user, principal.role)
    await proxy.relay(ws, upstream)


@router.websocket(VIEW_PREFIX)
async def view_websocket_root(ws: WebSocket) -> None:
    """The websocket of the page ``/view/`` (viser's client drops the trailing slash)."""
    await _view_websocket(ws, "")


@router.websocket(VIEW_PREFIX + "/{path:path}")
async def view_websocket(ws: WebSocket, path: str) -> None:
    await _view_websocket(ws, path)
