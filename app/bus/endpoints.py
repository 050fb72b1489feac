"""Zenoh endpoints: NeedleGuide only ever uses explicit ``tcp/HOST:PORT`` or ``tls/HOST:PORT`` ones."""

from __future__ import annotations

import re
from collections.abc import Sequence

from app.bus.errors import SessionError

__all__ = ["DEFAULT_ROUTER_ENDPOINT", "check_endpoints", "tcp_endpoint"]

DEFAULT_ROUTER_ENDPOINT = "tcp/127.0.0.1:7447"  # the launcher's embedded router (and zenohd's default port)
_ENDPOINT = re.compile(r"^(tcp|tls)/(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.\-]+):\d{1,5}(#.*)?$")


def tcp_endpoint(host: str, port: int) -> str:
    """``tcp/HOST:PORT`` (IPv6 hosts bracketed)."""
    return f"tcp/[{host}]:{port}" if ":" in host else f"tcp/{host}:{port}"


def check_endpoints(what: str, endpoints: str | Sequence[str]) -> list[str]:
    """The endpoints as a list, or :class:`SessionError` naming the first one that is not explicit."""
    items = [endpoints] if isinstance(endpoints, str) else list(endpoints)
    for endpoint in items:
        if not _ENDPOINT.match(endpoint):
            raise SessionError(f"{what} endpoint {endpoint!r} is not explicit: use tcp/HOST:PORT or tls/HOST:PORT")
    return items
