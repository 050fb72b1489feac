"""The role and the user of a dashboard connection, read once from its websocket upgrade request.

Contract of :func:`role_of`. The front door (app/api) authenticates the browser and proxies its websocket
to viser on 127.0.0.1; on that proxied upgrade request it sets ``X-NeedleGuide-Role: trainee|supervisor|
observer`` and ``X-NeedleGuide-User``, beside the run's secret (:data:`SECRET_HEADER`).
The dashboard's listener refuses, before the handshake, every request without that secret
(:mod:`app.dashboard.gate`), and :func:`role_of` reads the role header only from a request that carries it,
so the header is believed only when it comes from the front door. A header naming no role, or none at all,
means ``observer``. The role is fixed for the life of the connection.

Only under ``needleguide service dashboard --insecure-dev`` (no secret, loopback, a warning at start) does
a ``role`` query parameter of the websocket URL name the role, when no header does; for local development
without the front door.

What each role may do is :mod:`app.permissions` (one table for the REST API and this dashboard). This
module imports no viser (the front door's proxy uses its header names).
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any
from urllib.parse import parse_qs, urlsplit

from app.permissions import PERMISSIONS, Action, Role, check_permission, parse_role

if TYPE_CHECKING:
    from app.dashboard.gate import Gate

__all__ = [
    "PERMISSIONS",
    "ROLE_HEADER",
    "ROLE_QUERY",
    "SECRET_HEADER",
    "USER_HEADER",
    "Action",
    "Role",
    "check_permission",
    "role_from_request",
    "role_of",
    "user_from_headers",
    "user_of",
]

ROLE_HEADER = "X-NeedleGuide-Role"
SECRET_HEADER = "X-NeedleGuide-Dashboard-Secret"  # the run's secret, from the front door only
ROLE_QUERY = "role"  # read only by an --insecure-dev dashboard
USER_HEADER = "X-NeedleGuide-User"  # the front door's user of the token (names the trainee in the records)
_USER = re.compile(r"^[A-Za-z0-9_.\-]{1,64}$")


def role_from_request(headers: Mapping[str, str] | Any, path: str, *, query_allowed: bool = False) -> Role:
    """The role of an upgrade request (its headers and its path with the query string); the query only
    when ``query_allowed`` (an --insecure-dev dashboard) and no role header is present."""
    header = headers.get(ROLE_HEADER) if headers is not None else None
    if header is not None or not query_allowed:  # a header that is present but unknown does not fall through
        return parse_role(header) or Role.OBSERVER
    values = parse_qs(urlsplit(path).query).get(ROLE_QUERY, [])
    return parse_role(values[-1] if values else None) or Role.OBSERVER


def _upgrade_request(client: Any) -> Any:
    """The websocket upgrade request of a viser ``ClientHandle``, or None.

    viser 1.1.1 exposes no request on a ``ClientHandle``; it is read from the server's live websocket
    connection for ``client.client_id`` (``websockets``' ``ServerConnection.request``)."""
    try:
        server = client._viser_server
        connection = server._websock_server._live_connections.get(client.client_id)
        return connection.request
    except AttributeError:
        return None


def role_of(client: Any, gate: Gate) -> Role:
    """The role of a viser ``ClientHandle`` whose server's listener is ``gate``: see the module docstring.
    Anything missing, or a request without the secret, means observer."""
    request = _upgrade_request(client)
    if request is None or not gate.admits(request.headers):
        return Role.OBSERVER
    return role_from_request(request.headers, request.path, query_allowed=gate.insecure)


def user_of(client: Any, gate: Gate) -> str | None:
    """The user the front door named on the connection's upgrade request (:data:`USER_HEADER`), or None
    when there is none, it is not a valid user name, or the request has no secret. Only for the records:
    permissions go by role."""
    request = _upgrade_request(client)
    if request is None or not gate.admits(request.headers):
        return None
    return user_from_headers(request.headers)


def user_from_headers(headers: Mapping[str, str] | Any) -> str | None:
    """:data:`USER_HEADER` of an upgrade request if it is a valid user name, else None."""
    value = headers.get(USER_HEADER) if headers is not None else None
    return value if isinstance(value, str) and _USER.fullmatch(value) else None
