"""Typed errors of the front door; each maps to one HTTP status (see :mod:`app.api.handlers`)."""

from __future__ import annotations

from app.errors import NeedleGuideError

__all__ = [
    "ApiError",
    "BadGateway",
    "BadOrigin",
    "Conflict",
    "Forbidden",
    "NotFound",
    "ServiceUnavailable",
    "TooManyRequests",
    "Unauthorized",
    "Unprocessable",
    "UpstreamTimeout",
]


class ApiError(NeedleGuideError):
    """An error the client is told about: ``status`` and a message saying what was wrong."""

    status: int = 400

    def __init__(self, message: str) -> None:
        self.message = message
        super().__init__(message)


class Unauthorized(ApiError):
    status = 401


class Forbidden(ApiError):
    status = 403


class BadOrigin(Forbidden):
    """A state-changing request from a page of another origin (or a cookie without any Origin)."""


class NotFound(ApiError):
    status = 404


class Conflict(ApiError):
    status = 409


class Unprocessable(ApiError):
    status = 422


class TooManyRequests(ApiError):
    status = 429


class ServiceUnavailable(ApiError):
    """A service the request needs is not on the bus."""

    status = 503


class BadGateway(ApiError):
    """A process the front door proxies (the 3D dashboard) is not running or broke the connection."""

    status = 502


class UpstreamTimeout(ApiError):
    """A service is on the bus but did not answer in time."""

    status = 504
