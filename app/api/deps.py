"""FastAPI dependencies: the context, and permission checks (with the Origin check and command rate for changes).

Every route names the action it performs (:data:`app.permissions.Action`); whether the token's role may do it
is the one permission table of :mod:`app.permissions`, which the 3D dashboard checks too.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated

from fastapi import Depends, Request

from app.api.auth import Principal, authenticate, check_origin, require_permission
from app.api.context import ApiContext
from app.permissions import Action

__all__ = ["Ctx", "ReadPrincipal", "command", "context", "reader"]


def context(request: Request) -> ApiContext:
    ctx: ApiContext = request.app.state.ctx
    return ctx


Ctx = Annotated[ApiContext, Depends(context)]


def reader(action: Action = "view") -> Callable[[Request], Principal]:
    """A GET dependency: a token (header or cookie) whose role may do ``action``."""

    def dependency(request: Request) -> Principal:
        ctx = context(request)
        principal = authenticate(request, ctx.tokens)
        require_permission(principal, action)
        return principal

    return dependency


def command(action: Action) -> Callable[[Request], Principal]:
    """A state-changing dependency: a token whose role may do ``action``, an allowed Origin, the per-token rate."""

    def dependency(request: Request) -> Principal:
        ctx = context(request)
        principal = authenticate(request, ctx.tokens)
        check_origin(request, principal, ctx.api)
        require_permission(principal, action)
        ctx.limiter.take(principal.token_id)
        return principal

    return dependency


ReadPrincipal = Annotated[Principal, Depends(reader())]
