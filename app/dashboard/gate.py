"""Only the front door reaches the dashboard: a per-run secret checked by viser's listener before the handshake.

viser has no authentication, and a websocket from any web page (any ``Origin``) or any local process is
accepted by its listener and sent the whole shared scene. Binding to 127.0.0.1 keeps other machines out, not
the pages of the browser on this one (cross-site websocket hijacking). So the launcher makes one secret per
run (``NEEDLEGUIDE_DASHBOARD_SECRET``, 32 random bytes), the front door presents it as :data:`SECRET_HEADER`
on every proxied HTTP request and websocket upgrade (:mod:`app.api.proxy`), and the dashboard's listener
answers every request without it ``403 Forbidden`` before the websocket handshake, whatever its Origin, query
or other headers: no connection is opened, so no scene message is ever sent. A browser cannot send it: the
front door never forwards a browser's headers upstream, and a page cannot read it.

How. viser 1.1.1 offers no hook into its listener: ``viser.infra.WebsockServer`` opens it with
``websockets.asyncio.server.serve(..., process_request=<its file server>)`` inside its own thread, and keeps
neither the server nor the function. :func:`open_viser` therefore wraps that listener: while the
``ViserServer`` is being constructed (its constructor returns only once the listener is up), it puts a
wrapper of ``websockets.asyncio.server.serve`` in place that hands ``serve`` :meth:`Gate.process_request`
around viser's own ``process_request``, and puts the original back. ``websockets`` calls ``process_request``
for every request, plain HTTP and upgrades alike, before it answers; returning a response there refuses the
request at the handshake. If viser ever opens its listener another way, the wrapper is not called and
:func:`open_viser` stops the server and raises (the dashboard fails closed rather than run open).

The other way would have been a Unix socket that only the front door's user can open. viser binds TCP
only (its ``serve`` call takes a host and a port), so that too would have meant wrapping its listener, and
the front door's HTTP client, its websocket client and every tool that reaches the dashboard would have
needed a Unix-socket transport; a 403 at the handshake on the same port also answers a probe plainly.

``--insecure-dev`` (:meth:`Gate.insecure_dev`) leaves the secret out, for development without the front
door: loopback only, a warning at start, and the role then also from a ``role`` query parameter
(:mod:`app.dashboard.roles`). ``needleguide up`` never uses it.
"""

from __future__ import annotations

import hmac
import http
import logging
import threading
from collections.abc import Awaitable, Callable, Mapping
from typing import Any

import viser
import websockets.asyncio.server
from websockets.asyncio.server import ServerConnection
from websockets.http11 import Request, Response

from app.bus.counters import MessageCounters
from app.dashboard.errors import DashboardError
from app.dashboard.roles import SECRET_HEADER
from app.services.settings import MIN_SECRET_CHARS, Settings

__all__ = ["MIN_SECRET_CHARS", "REFUSED_KEY", "SECRET_HEADER", "SECRET_VARIABLE", "Gate", "gate_for", "open_viser"]

SECRET_VARIABLE = "NEEDLEGUIDE_DASHBOARD_SECRET"  # Settings.dashboard_secret, from the launcher
REFUSED_KEY = "viser/handshake"  # the counters' name of requests refused for want of the secret
REFUSAL_TEXT = "403 Forbidden: the 3D dashboard is reached only through the NeedleGuide front door (/view/)\n"

ProcessRequest = Callable[[ServerConnection, Request], Awaitable[Response | None] | Response | None]
_SERVE_LOCK = threading.Lock()  # one ViserServer built under the wrapper at a time

_log = logging.getLogger("app.dashboard.gate")


class Gate:
    """The front-door check of one dashboard listener: the secret, or nothing (``insecure``)."""

    def __init__(self, secret: str | None, *, counters: MessageCounters | None = None) -> None:
        if secret is not None and len(secret) < MIN_SECRET_CHARS:
            raise DashboardError(f"the dashboard secret needs at least {MIN_SECRET_CHARS} characters")
        self._secret = None if secret is None else secret.encode()
        self.counters = counters if counters is not None else MessageCounters(logger=_log)
        self.installed = 0  # listeners opened behind this gate (open_viser checks it is not 0)

    @classmethod
    def insecure_dev(cls, *, counters: MessageCounters | None = None) -> Gate:
        """No secret: every request is let through (``needleguide service dashboard --insecure-dev``)."""
        return cls(None, counters=counters)

    @property
    def insecure(self) -> bool:
        return self._secret is None

    @property
    def refused(self) -> int:
        return self.counters.get(REFUSED_KEY).rejected

    def admits(self, headers: Mapping[str, str] | Any) -> bool:
        """Whether a request with ``headers`` carries the secret (constant-time); always, when insecure."""
        if self._secret is None:
            return True
        presented = headers.get(SECRET_HEADER) if headers is not None else None
        if not isinstance(presented, str):
            return False
        return hmac.compare_digest(presented.encode("utf-8", "replace"), self._secret)

    def process_request(self, inner: ProcessRequest | None) -> ProcessRequest:
        """``websockets``' ``process_request``: 403 without the secret, else ``inner`` (viser's file server)."""

        def guarded(connection: ServerConnection, request: Request) -> Awaitable[Response | None] | Response | None:
            if not self.admits(request.headers):
                upgrade = request.headers.get("Upgrade", "").lower() == "websocket"
                origin = (request.headers.get("Origin") or "none")[:100]
                peer = connection.remote_address
                self.counters.reject(
                    REFUSED_KEY,
                    f"{'websocket upgrade' if upgrade else 'HTTP request'} {request.path[:100]!r} from {peer} "
                    f"(Origin {origin}) without the front door's secret: 403",
                )
                return connection.respond(http.HTTPStatus.FORBIDDEN, REFUSAL_TEXT)
            return None if inner is None else inner(connection, request)

        return guarded


def gate_for(settings: Settings, counters: MessageCounters, *, insecure_dev: bool = False) -> Gate:
    """The gate of a dashboard with ``settings``: their ``dashboard_secret``, or none under ``insecure_dev``;
    :class:`DashboardError` when there is no secret and no ``insecure_dev``."""
    if insecure_dev:
        return Gate.insecure_dev(counters=counters)
    if settings.dashboard_secret is None:
        raise DashboardError(
            f"no {SECRET_VARIABLE}: the dashboard admits only the front door, which presents that secret; "
            "`needleguide up` makes one per run (started apart, give both services the same one), and "
            "`needleguide service dashboard --insecure-dev` runs without it for local development"
        )
    return Gate(settings.dashboard_secret.get_secret_value(), counters=counters)


def open_viser(gate: Gate, *, host: str, port: int, **kwargs: Any) -> viser.ViserServer:
    """A ``viser.ViserServer`` on ``host:port`` whose listener runs ``gate`` before every handshake (see
    the module docstring); :class:`DashboardError` if viser opened its listener without it."""
    original = websockets.asyncio.server.serve

    def serve(*args: Any, process_request: ProcessRequest | None = None, **options: Any) -> Any:
        gate.installed += 1
        return original(*args, process_request=gate.process_request(process_request), **options)

    with _SERVE_LOCK:
        websockets.asyncio.server.serve = serve  # type: ignore[misc, assignment]
        try:
            server = viser.ViserServer(host=host, port=port, **kwargs)
        finally:
            websockets.asyncio.server.serve = original  # type: ignore[misc]
    if not gate.installed:
        server.stop()
        raise DashboardError(
            f"viser {viser.__version__} did not open its listener through websockets.asyncio.server.serve, "
            "so the front door's secret cannot be checked; the dashboard does not run without that check"
        )
    if gate.insecure:
        _log.warning(
            "INSECURE DEV MODE: the dashboard on %s:%d admits any local page or process without the front "
            "door's secret, and a ?role= query names the role; never use it with a real master",
            host,
            server.get_port(),
        )
    return server
