"""FastAPI dependencies: the context, and role checks (with the Origin check and command rate for changes)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated

from fastapi import Depends, Request

from app.api.auth import Principal, authenticate, check_origin, require_role
from app.api.context import ApiContext
from app.api.settings import ROLES, Role

__all__ = ["Ctx", "ReadPrincipal", "command", "context", "reader"]


def context(request: Request) -> ApiContext:
    ctx: ApiContext = request.app.state.ctx
    return ctx


Ctx = Annotated[ApiContext, Depends(context)]


def reader(*roles: Role) -> Callable[[Request], Principal]:
    """A GET dependency: any valid token (or one of ``roles``)."""
    allowed = roles or ROLES

    def dependency(request: Request) -> Principal:
        ctx = context(request)
        principal = authenticate(request, ctx.tokens)
        require_role(principal, allowed)
        return principal

    return dependency


def command(*roles: Role) -> Callable[[Request], Principal]:
    """A state-changing dependency: a token of ``roles``, an allowed Origin, and the per-token rate."""

    def dependency(request: Request) -> Principal:
        ctx = context(request)
        principal = authenticate(request, ctx.tokens)
        check_origin(request, principal, ctx.api)
        require_role(principal, roles)
        ctx.limiter.take(principal.token_id)
        return principal

    return dependency


ReadPrincipal = Annotated[Principal, Depends(reader())]
