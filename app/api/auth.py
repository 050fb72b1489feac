"""Bearer tokens to roles, the permission and Origin checks of requests, and the per-token command rate.

A token comes from ``Authorization: Bearer``, else the ``needleguide_token`` cookie that a sign-in link sets.
A ``token`` query parameter is taken only where a sign-in link lands (``/?token=``, ``/view/?token=``, the
pages: ``authenticate(..., query_allowed=True)``), which stores it in the cookie and redirects it out of the
address bar; anywhere else (all of ``/api/v1``) a query token is refused with a 401 that says so, since a
token in a URL ends up in logs, the history and Referer headers. A cookie is sent by the browser on its own,
so a state-changing request authenticated by one must carry an allowed ``Origin`` (CSRF); a configured Origin
is checked whatever the token came with. Every comparison of tokens runs in constant time. What a role may do
is :mod:`app.permissions`, the table the 3D dashboard checks too.
"""

from __future__ import annotations

import hashlib
import hmac
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Literal

from fastapi import Request
from starlette.requests import HTTPConnection

from app.api.errors import BadOrigin, Forbidden, TooManyRequests, Unauthorized
from app.api.settings import ApiSettings, TokenGrant
from app.permissions import Action, PermissionRefused, Role, check_permission

__all__ = [
    "COOKIE_NAME",
    "CommandRateLimiter",
    "Principal",
    "TokenTable",
    "authenticate",
    "check_origin",
    "require_permission",
]

COOKIE_NAME = "needleguide_token"
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
Source = Literal["header", "query", "cookie"]


@dataclass(frozen=True, slots=True)
class Principal:
    """Who made a request: user, role, a digest of the token (never the token) and where the token came from."""

    user: str
    role: Role
    token_id: str
    source: Source


class TokenTable:
    """The configured tokens; ``lookup`` compares against every one in constant time."""

    def __init__(self, tokens: Mapping[str, TokenGrant]) -> None:
        self._tokens = [(token.encode(), grant) for token, grant in tokens.items()]

    def lookup(self, token: str) -> TokenGrant | None:
        candidate = token.encode()
        found: TokenGrant | None = None
        for known, grant in self._tokens:
            if hmac.compare_digest(known, candidate):
                found = grant
        return found


def _token_of(request: HTTPConnection, *, query_allowed: bool) -> tuple[str, Source] | None:
    if "token" in request.query_params and not query_allowed:
        raise Unauthorized(
            "a token in the URL is accepted only by a sign-in link (/?token=...); "
            "send it as Authorization: Bearer <token>, or sign in for the cookie"
        )
    header = request.headers.get("authorization")
    if header is not None:
        scheme, _, value = header.partition(" ")
        return (value.strip(), "header") if scheme.lower() == "bearer" else ("", "header")
    if (query := request.query_params.get("token")) is not None:
        return query, "query"
    if (cookie := request.cookies.get(COOKIE_NAME)) is not None:
        return cookie, "cookie"
    return None


def authenticate(request: HTTPConnection, table: TokenTable, *, query_allowed: bool = False) -> Principal:
    """The principal of an HTTP request or websocket upgrade; :class:`Unauthorized` without a valid token, or
    with a ``token`` query parameter unless ``query_allowed`` (where a sign-in link lands)."""
    found = _token_of(request, query_allowed=query_allowed)
    if found is None:
        raise Unauthorized("a token is required: Authorization: Bearer <token> (or the sign-in link)")
    token, source = found
    grant = table.lookup(token) if 0 < len(token) <= 256 else None
    if grant is None:
        raise Unauthorized("the token is not valid")
    digest = hashlib.sha256(token.encode()).hexdigest()[:16]
    return Principal(user=grant.user, role=grant.role, token_id=digest, source=source)


def check_origin(request: Request, principal: Principal, settings: ApiSettings) -> None:
    """Refuse a state-changing request from a foreign page (:class:`BadOrigin`)."""
    if request.method in SAFE_METHODS:
        return
    origin = request.headers.get("origin")
    if origin is None:
        if principal.source == "cookie":
            raise BadOrigin("a request signed in by cookie must carry the Origin of the front door")
        return
    if origin not in settings.origins:
        raise BadOrigin(f"origin {origin[:100]!r} may not change state here")


def require_permission(principal: Principal, action: Action) -> None:
    """:class:`Forbidden` unless the principal's role may do ``action`` (:mod:`app.permissions`)."""
    try:
        check_permission(principal.role, action)
    except PermissionRefused as exc:
        raise Forbidden(str(exc)) from None


class CommandRateLimiter:
    """A token bucket per token: ``rate_per_s`` commands a second on average, ``burst`` at once."""

    def __init__(self, rate_per_s: float, burst: int, clock: Callable[[], float] = time.monotonic) -> None:
        self.rate_per_s = rate_per_s
        self.burst = float(burst)
        self._clock = clock
        self._lock = threading.Lock()
        self._buckets: dict[str, tuple[float, float]] = {}  # token_id -> (tokens left, last refill time)

    def take(self, token_id: str) -> None:
        """Spend one command of ``token_id``'s bucket; :class:`TooManyRequests` if it is empty."""
        now = self._clock()
        with self._lock:
            left, then = self._buckets.get(token_id, (self.burst, now))
            left = min(self.burst, left + (now - then) * self.rate_per_s)
            if left < 1.0:
                self._buckets[token_id] = (left, now)
                raise TooManyRequests(f"more than {self.rate_per_s:g} commands a second; slow down")
            self._buckets[token_id] = (left - 1.0, now)
