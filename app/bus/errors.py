"""Typed errors of the wire. A service catches :class:`MessageRejected`, counts it and keeps running."""

from __future__ import annotations

from app.errors import NeedleGuideError

__all__ = [
    "BusError",
    "BusTimeout",
    "InvalidKeyError",
    "InvalidMessage",
    "InvalidRate",
    "MessageRejected",
    "NonFiniteRejected",
    "NonFiniteValues",
    "RemoteError",
    "SessionError",
]


class BusError(NeedleGuideError):
    """Base class of every error raised by :mod:`app.bus`."""


class MessageRejected(BusError, ValueError):
    """A payload on ``key`` was refused: malformed, truncated, oversized, NaN-carrying or of the wrong type.

    ``reason`` says what was wrong and, where it helps, what is allowed. It never contains the payload
    itself (which may be megabytes of garbage), only its length.
    """

    def __init__(self, key: str, reason: str) -> None:
        self.key = key
        self.reason = reason
        super().__init__(f"message on '{key}' rejected: {reason}")


class InvalidMessage(BusError, ValueError):
    """A message built on our side is not sendable (wrong length, NaN, unnormalised quaternion, bad enum).

    Raised when constructing a message; a decoder turns it into :class:`MessageRejected` for its key.
    """


class NonFiniteValues(InvalidMessage):
    """A message with NaN or infinite numbers where it needs finite ones."""


class NonFiniteRejected(MessageRejected):
    """A received payload refused because it carries NaN or infinite numbers (:class:`NonFiniteValues`):
    a consumer that must latch on bad numbers (the guidance) tells it from a malformed payload by type."""


class InvalidRate(BusError, ValueError):
    """An expected stream rate or period count that is not a positive finite number."""


class InvalidKeyError(BusError, ValueError):
    """A key-expression part (prefix, arm, service or command name) is not allowed."""

    def __init__(self, what: str, value: str, allowed: str) -> None:
        self.what = what
        self.value = value
        super().__init__(f"invalid {what} {value!r}: {allowed}")


class SessionError(BusError):
    """A Zenoh session, router or endpoint could not be opened or is misconfigured."""


class BusTimeout(BusError, TimeoutError):
    """Nothing answered on ``key`` within ``timeout_s`` (no queryable, no reply, no matching subscriber)."""

    def __init__(self, key: str, timeout_s: float, what: str = "reply") -> None:
        self.key = key
        self.timeout_s = timeout_s
        super().__init__(f"no {what} on '{key}' within {timeout_s:g} s")


class RemoteError(BusError):
    """A queryable answered with an error (for example a config ``set`` it refused); ``reason`` is its message."""

    def __init__(self, key: str, reason: str) -> None:
        self.key = key
        self.reason = reason
        super().__init__(f"'{key}' answered with an error: {reason}")
