"""Exception handlers: every error a client can cause becomes a 4xx (never a 500) with a readable message."""

from __future__ import annotations

import logging
from typing import Any, cast

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from app.api.errors import ApiError, Unauthorized
from app.bus.errors import BusTimeout, SessionError
from app.control.errors import InvalidGain

__all__ = ["install_handlers"]

_log = logging.getLogger("app.api")


def _error(status: int, detail: Any, headers: dict[str, str] | None = None) -> JSONResponse:
    return JSONResponse({"detail": detail}, status_code=status, headers=headers)


def _validation_errors(exc: RequestValidationError) -> list[dict[str, Any]]:
    # Only location, message and type: the offending input may be NaN (not JSON) or megabytes long.
    return [
        {
            "loc": [str(part) for part in e.get("loc", ())],
            "msg": str(e.get("msg", ""))[:300],
            "type": str(e.get("type")),
        }
        for e in list(exc.errors())[:10]
    ]


async def _api_error(_request: Request, exc: Exception) -> JSONResponse:
    exc = cast(ApiError, exc)  # registered for ApiError only
    headers = {"WWW-Authenticate": "Bearer"} if isinstance(exc, Unauthorized) else None
    return _error(exc.status, exc.message, headers)


async def _invalid_request(_request: Request, exc: Exception) -> JSONResponse:
    return _error(422, _validation_errors(cast(RequestValidationError, exc)))


async def _invalid_gain(_request: Request, exc: Exception) -> JSONResponse:
    return _error(422, str(exc))


async def _bus_down(_request: Request, exc: Exception) -> JSONResponse:
    return _error(503, f"the bus did not answer: {exc}")


async def _unexpected(request: Request, exc: Exception) -> JSONResponse:
    _log.exception("unexpected error on %s %s", request.method, request.url.path, exc_info=exc)
    return _error(500, "internal error (logged)")


def install_handlers(app: FastAPI) -> None:
    app.add_exception_handler(ApiError, _api_error)
    app.add_exception_handler(RequestValidationError, _invalid_request)
    app.add_exception_handler(InvalidGain, _invalid_gain)
    app.add_exception_handler(BusTimeout, _bus_down)
    app.add_exception_handler(SessionError, _bus_down)
    app.add_exception_handler(Exception, _unexpected)
