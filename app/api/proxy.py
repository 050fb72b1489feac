"""The front door's reverse proxy to the 3D dashboard: viser's HTTP and websocket on 127.0.0.1, never the browser's.

viser has no authentication and accepts a websocket from any page, so it binds to 127.0.0.1, its listener
refuses (403, before the handshake) every request without the run's secret (:mod:`app.dashboard.gate`), and
browsers reach it only through this proxy (routes in :mod:`app.api.routers.view`, under :data:`VIEW_PREFIX`),
which presents the secret (``Settings.dashboard_secret``) as ``X-NeedleGuide-Dashboard-Secret`` on every
request and upgrade it sends upstream. The contract:

* **HTTP** ``GET /view/PATH`` goes to ``http://127.0.0.1:PORT/PATH`` with only ``Accept``, ``Accept-Encoding`` and
  ``Accept-Language`` of the browser's headers, and no query (viser's server reads none; its page reads the query
  from the address bar itself). The answer's status, ``Content-Type``, ``Content-Encoding``, ``Content-Length`` and
  body come back unchanged (a gzip body stays gzip), with :data:`VIEW_CSP` on the page.
* **Websocket.** viser's client (1.1.1, ``client/src/App.tsx``) opens its websocket at the page's own address with
  the ``ws``/``wss`` scheme, the query and a trailing slash removed: the page ``/view/`` connects to ``/view``. It
  offers the subprotocol ``viser-v<version>``; viser selects it and refuses any other version (close 1002). The
  proxy opens ``ws://127.0.0.1:PORT/PATH`` offering the browser's subprotocols, accepts the browser with the one
  viser selected, and sets ``X-NeedleGuide-Role: <role of the token>`` and ``X-NeedleGuide-User: <its user>`` on
  that upstream upgrade request (the user names the training records' trainee of an accept sent from the page),
  beside the secret. Nothing else of the browser's request goes upstream (no cookie, no token, no query), so
  neither a forged role header nor a ``role`` query parameter reaches :func:`app.dashboard.roles.role_of`, and
  nothing the dashboard answers carries the secret back (only the headers listed below return).
* Frames, binary and text, are relayed unchanged both ways; when either side closes, the other is closed with
  the same code (codes that may not be sent on the wire become 1000, or 1001 / 1014 for a connection lost).

Every call is asynchronous (httpx, ``websockets``' asyncio client): a slow or dead dashboard never blocks the
front door's event loop. A dashboard that is not running is a :class:`~app.api.errors.BadGateway` (502), one that
does not answer in ``ApiSettings.dashboard_timeout_s`` an :class:`~app.api.errors.UpstreamTimeout` (504).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass, field
from urllib.parse import quote

import httpx
from starlette.background import BackgroundTask
from starlette.responses import StreamingResponse
from starlette.websockets import WebSocket, WebSocketDisconnect, WebSocketState
from websockets.asyncio.client import ClientConnection, connect
from websockets.exceptions import ConnectionClosed, InvalidHandshake, InvalidStatus, InvalidURI
from websockets.typing import Subprotocol

from app.api.errors import BadGateway, NotFound, UpstreamTimeout
from app.dashboard.roles import ROLE_HEADER, SECRET_HEADER, USER_HEADER

__all__ = [
    "CONNECT_TIMEOUT_S",
    "VIEW_CSP",
    "VIEW_PREFIX",
    "ProxyStats",
    "ViewProxy",
    "sendable_close_code",
]

VIEW_PREFIX = "/view"
DASHBOARD_HOST = "127.0.0.1"  # the dashboard binds to loopback only (app.dashboard.service)
CONNECT_TIMEOUT_S = 3.0  # to open a TCP connection to the dashboard (refused at once when it is not running) [s]
MAX_CLOSE_REASON_BYTES = 123  # RFC 6455 section 5.5: a control frame's payload is at most 125 bytes
FORWARDED_REQUEST_HEADERS = ("accept", "accept-encoding", "accept-language")
RETURNED_RESPONSE_HEADERS = ("content-type", "content-encoding", "content-length")
# viser's page is one file whose loader inflates its code with WebAssembly (zstd) and runs it as an inline
# module script; it draws images from data:/blob: URLs and talks only to its own origin (ws included in 'self').
VIEW_CSP = (
    "default-src 'self'; script-src 'self' 'unsafe-inline' 'wasm-unsafe-eval' blob:; worker-src 'self' blob: data:; "
    "style-src 'self' 'unsafe-inline'; img-src 'self' data: blob:; font-src 'self' data:; "
    "connect-src 'self' data: blob:; frame-ancestors 'none'; base-uri 'none'; form-action 'none'"
)
_LOST_DASHBOARD = 1014  # "bad gateway": the dashboard's side of the relay went away without a close frame
_GOING_AWAY = 1001
_NOT_SENDABLE = frozenset({1004, 1005, 1006, 1015})  # reserved: never sent in a close frame

_log = logging.getLogger("app.api.proxy")


def sendable_close_code(code: int | None, *, lost: int) -> int:
    """A close code that may go on the wire for one received as ``code`` (None or 1006: ``lost``; 1005: 1000)."""
    if code is None or code == 1006:
        return lost
    if code in _NOT_SENDABLE or not (1000 <= code <= 1014 or 3000 <= code <= 4999):
        return 1000
    return code


def _reason(text: str | None) -> str:
    encoded = (text or "").encode()[:MAX_CLOSE_REASON_BYTES]
    return encoded.decode(errors="ignore")


def _upstream_path(path: str) -> str:
    """``/PATH`` percent-encoded; :class:`NotFound` for a ``..`` segment (nothing above viser's client files)."""
    if any(segment == ".." for segment in path.replace("\\", "/").split("/")):
        raise NotFound("no such view")
    return "/" + quote(path, safe="/")


@dataclass
class ProxyStats:
    """What the proxy did since the front door started (read by tests and logged refusals)."""

    http_requests: int = 0
    websockets_open: int = 0
    websockets_total: int = 0
    frames_to_dashboard: int = 0
    frames_to_browser: int = 0
    refused: Counter[str] = field(default_factory=Counter)  # reason -> count: token, origin, dashboard


class ViewProxy:
    """The proxy of one front door to the dashboard on ``127.0.0.1:port``; opened and closed in the app's lifespan."""

    def __init__(self, *, port: int, timeout_s: float, secret: str | None, host: str = DASHBOARD_HOST) -> None:
        """``secret``: the run's dashboard secret (None only for a dashboard run with --insecure-dev)."""
        self.host = host
        self.port = port
        self.timeout_s = timeout_s  # for an answer, or a websocket handshake, of the dashboard [s]
        self.stats = ProxyStats()
        self._secret = {SECRET_HEADER: secret} if secret is not None else {}
        if secret is None:
            _log.warning("no dashboard secret (NEEDLEGUIDE_DASHBOARD_SECRET): only an --insecure-dev dashboard answers")
        self._http = httpx.AsyncClient(
            base_url=f"http://{host}:{port}",
            timeout=httpx.Timeout(timeout_s, connect=min(CONNECT_TIMEOUT_S, timeout_s)),
            follow_redirects=False,
            trust_env=False,  # loopback: no HTTP(S)_PROXY from the environment
        )

    @property
    def address(self) -> str:
        return f"{self.host}:{self.port}"

    def _down(self, exc: BaseException) -> BadGateway:
        self.stats.refused["dashboard"] += 1
        return BadGateway(
            f"the 3D dashboard is not running on {self.address} ({type(exc).__name__}); "
            "start it with `needleguide up` (or `needleguide service dashboard`)"
        )

    def _slow(self) -> UpstreamTimeout:
        self.stats.refused["dashboard"] += 1
        return UpstreamTimeout(f"the 3D dashboard on {self.address} did not answer in {self.timeout_s:g} s")

    async def aclose(self) -> None:
        await self._http.aclose()

    # ------------------------------------------------------------------ HTTP
    async def fetch(self, path: str, headers: Mapping[str, str]) -> StreamingResponse:
        """The dashboard's answer to ``GET /path``, streamed back as it arrives (see the module docstring)."""
        self.stats.http_requests += 1
        forwarded = {name: value for name in FORWARDED_REQUEST_HEADERS if (value := headers.get(name)) is not None}
        forwarded.setdefault("accept-encoding", "identity")  # else httpx asks for gzip the browser may not take
        forwarded.update(self._secret)
        request = self._http.build_request("GET", _upstream_path(path), headers=forwarded)
        try:
            upstream = await self._http.send(request, stream=True)
        except httpx.TimeoutException as exc:
            raise self._slow() from exc
        except httpx.TransportError as exc:
            raise self._down(exc) from exc
        returned = {name: value for name in RETURNED_RESPONSE_HEADERS if (value := upstream.headers.get(name))}
        if returned.get("content-type", "").startswith("text/html"):
            returned["content-security-policy"] = VIEW_CSP
        return StreamingResponse(
            upstream.aiter_raw(),
            status_code=upstream.status_code,
            headers=returned,
            background=BackgroundTask(upstream.aclose),
        )

    # ------------------------------------------------------------------ websocket
    async def open_upstream(
        self, path: str, *, role: str, subprotocols: list[str], user: str | None = None
    ) -> ClientConnection:
        """The dashboard's websocket for a browser of ``role`` (and ``user``); :class:`BadGateway` (down) or
        :class:`UpstreamTimeout` (no answer to the handshake) if it cannot be opened."""
        url = f"ws://{self.address}{_upstream_path(path)}"
        try:
            return await connect(
                url,
                subprotocols=[Subprotocol(p) for p in subprotocols] or None,  # [] would send an empty header
                additional_headers={ROLE_HEADER: role, **({USER_HEADER: user} if user else {}), **self._secret},
                compression=None,  # as viser's own server: deflating every scene update costs more than it saves
                max_size=None,  # viser's messages reach 50 MB (its own limit); the dashboard is trusted
                open_timeout=self.timeout_s,
                proxy=None,
            )
        except TimeoutError as exc:
            raise self._slow() from exc
        except InvalidStatus as exc:
            self.stats.refused["dashboard"] += 1
            status = exc.response.status_code
            hint = (
                "; the front door and the dashboard need the same NEEDLEGUIDE_DASHBOARD_SECRET" if status == 403 else ""
            )
            raise BadGateway(f"the 3D dashboard on {self.address} refused the websocket (HTTP {status}){hint}") from exc
        except (OSError, InvalidHandshake, InvalidURI) as exc:
            raise self._down(exc) from exc

    async def relay(self, browser: WebSocket, upstream: ClientConnection) -> None:
        """Relay frames between an accepted ``browser`` and ``upstream`` until either closes; then close both."""
        self.stats.websockets_open += 1
        self.stats.websockets_total += 1
        to_dashboard = asyncio.create_task(self._browser_to_dashboard(browser, upstream))
        to_browser = asyncio.create_task(self._dashboard_to_browser(upstream, browser))
        tasks = (to_dashboard, to_browser)
        try:
            await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for task in tasks:
                task.cancel()
            results = await asyncio.gather(*tasks, return_exceptions=True)
            self.stats.websockets_open -= 1
            await self._close_both(browser, upstream, results[0], results[1])

    async def _browser_to_dashboard(self, browser: WebSocket, upstream: ClientConnection) -> tuple[int | None, str]:
        while True:
            message = await browser.receive()
            if message["type"] == "websocket.disconnect":
                return message.get("code"), str(message.get("reason") or "")
            data = message.get("bytes")
            text = message.get("text")
            if data is not None:
                await upstream.send(data)
            elif text is not None:
                await upstream.send(text)
            else:
                continue
            self.stats.frames_to_dashboard += 1

    async def _dashboard_to_browser(self, upstream: ClientConnection, browser: WebSocket) -> tuple[int | None, str]:
        try:
            async for data in upstream:
                if isinstance(data, bytes):
                    await browser.send_bytes(data)
                else:
                    await browser.send_text(data)
                self.stats.frames_to_browser += 1
        except ConnectionClosed:
            pass
        return upstream.close_code, upstream.close_reason or ""

    async def _close_both(
        self,
        browser: WebSocket,
        upstream: ClientConnection,
        from_browser: tuple[int | None, str] | BaseException,
        from_dashboard: tuple[int | None, str] | BaseException,
    ) -> None:
        """Close the side that is still open with the code of the side that closed first."""
        if isinstance(from_dashboard, tuple):  # the dashboard closed: tell the browser the same
            code = sendable_close_code(from_dashboard[0], lost=_LOST_DASHBOARD)
            reason = from_dashboard[1]
        elif isinstance(from_browser, tuple):
            code = sendable_close_code(from_browser[0], lost=_GOING_AWAY)
            reason = from_browser[1]
        else:  # both sides failed (a send to a vanished peer, or the front door shutting down)
            code, reason = _GOING_AWAY, "the front door closed the view"
        await upstream.close(code, _reason(reason))
        if browser.application_state is WebSocketState.CONNECTED and browser.client_state is WebSocketState.CONNECTED:
            with contextlib.suppress(WebSocketDisconnect, RuntimeError):  # the browser vanished while we closed
                await browser.close(code, _reason(reason))
