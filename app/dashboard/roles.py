"""Who may do what on the dashboard, decided on the server for each websocket connection.

Contract of :func:`role_of`. The front door (app/api) authenticates the browser and proxies its
websocket to viser on 127.0.0.1; on that proxied upgrade request it sets the header
``X-NeedleGuide-Role: trainee|supervisor|observer`` (and must drop any such header or ``role`` query
parameter the browser sent). :func:`role_of` reads, in order, that header, then a ``role`` query
parameter of the websocket URL (for local development without the front door), and defaults to
``observer`` when neither is present or the value is not a known role. The role is read once, when the
connection opens, and is fixed for the life of the connection. The dashboard itself binds only to
127.0.0.1; it trusts the front door, not the browser.

Permissions are data (:data:`PERMISSIONS`): trainee drives (the hand on the simulated master, guidance
on/off, accept, reset, "Run stitch") and may move the simulated needle; the supervisor also sets gains and changes
the scenario and the system settings (force cap, motion scale, the optimiser's H: ``configure``); the
observer sees everything and changes nothing. Moving the needle stands in for the
needle moving in the tissue (the sim plays the tracker); it is given to the trainee too because
watching z* and the cost map follow the needle is part of the training, and the records compare each
grasp with the optimum for the needle where it was, so it cannot flatter an attempt.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from enum import StrEnum
from typing import Any, Literal, get_args
from urllib.parse import parse_qs, urlsplit

from app.dashboard.errors import PermissionRefused

__all__ = [
    "PERMISSIONS",
    "ROLE_HEADER",
    "ROLE_QUERY",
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
ROLE_QUERY = "role"
USER_HEADER = "X-NeedleGuide-User"  # the front door's user of the token (names the trainee in the records)
_USER = re.compile(r"^[A-Za-z0-9_.\-]{1,64}$")

Action = Literal[
    "accept_grasp",
    "configure",
    "drive",
    "guidance_enable",
    "move_needle",
    "reset",
    "run_stitch",
    "set_gains",
    "set_scenario",
]


class Role(StrEnum):
    TRAINEE = "trainee"
    SUPERVISOR = "supervisor"
    OBSERVER = "observer"


PERMISSIONS: Mapping[Role, frozenset[Action]] = {
    Role.TRAINEE: frozenset({"accept_grasp", "drive", "guidance_enable", "move_needle", "reset", "run_stitch"}),
    Role.SUPERVISOR: frozenset(get_args(Action)),  # every action there is
    Role.OBSERVER: frozenset(),
}


def _parse(value: str | None) -> Role | None:
    if value is None:
        return None
    try:
        return Role(value.strip().lower())
    except ValueError:
        return None


def role_from_request(headers: Mapping[str, str] | Any, path: str) -> Role:
    """The role of an upgrade request (its headers and its path with the query string)."""
    header = headers.get(ROLE_HEADER) if headers is not None else None
    from_header = _parse(header)
    if header is not None:  # a header that is present but unknown does not fall through to the query
        return from_header or Role.OBSERVER
    values = parse_qs(urlsplit(path).query).get(ROLE_QUERY, [])
    return _parse(values[-1] if values else None) or Role.OBSERVER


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


def role_of(client: Any) -> Role:
    """The role of a viser ``ClientHandle``: see the module docstring for the contract. Anything missing
    means observer."""
    request = _upgrade_request(client)
    if request is None:
        return Role.OBSERVER
    return role_from_request(request.headers, request.path)


def user_of(client: Any) -> str | None:
    """The user the front door named on the connection's upgrade request (:data:`USER_HEADER`), or None
    when there is none or it is not a valid user name. Only for the records: permissions go by role."""
    request = _upgrade_request(client)
    return None if request is None else user_from_headers(request.headers)


def user_from_headers(headers: Mapping[str, str] | Any) -> str | None:
    """:data:`USER_HEADER` of an upgrade request if it is a valid user name, else None."""
    value = headers.get(USER_HEADER) if headers is not None else None
    return value if isinstance(value, str) and _USER.fullmatch(value) else None


def check_permission(role: Role, action: Action) -> None:
    """Raise :class:`PermissionRefused` unless ``role`` may do ``action``."""
    if action not in PERMISSIONS[role]:
        allowed = sorted(r.value for r, actions in PERMISSIONS.items() if action in actions)
        raise PermissionRefused(f"a {role.value} may not {action.replace('_', ' ')}; allowed for: {', '.join(allowed)}")
