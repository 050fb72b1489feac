"""The decoder contract every payload type on the bus follows.

A codec turns one message type into bytes and back. ``decode`` never raises anything but
:class:`~app.bus.errors.MessageRejected`: bytes that are too many (checked first, before any parsing),
truncated, malformed, NaN-carrying or of the wrong type are all refused with a reason.
:class:`FrameChecked` adds the one check of a header's frame: a pose or wrench expressed in another frame
than its key's (:meth:`app.bus.keys.RobotKeys.frame_of`) is refused too, before any service sees it.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, Protocol, TypeVar

from app.bus.errors import InvalidMessage, MessageRejected

__all__ = ["DEFAULT_CDR_MAX_BYTES", "DEFAULT_JSON_MAX_BYTES", "Codec", "FrameChecked", "Framed", "check_size"]

# The largest robot message is a 7-joint JointState of about 300 B; 64 KiB leaves room for long names.
DEFAULT_CDR_MAX_BYTES = 64 * 1024
# The largest JSON message is the cost map: 128 x 128 cells of about 20 characters each is about 330 KB.
DEFAULT_JSON_MAX_BYTES = 1024 * 1024

T = TypeVar("T")
M = TypeVar("M")


class Codec(Protocol[T]):
    """Encodes and decodes one message type; ``type_name`` names it (ROS type or schema name)."""

    @property
    def type_name(self) -> str: ...

    @property
    def max_bytes(self) -> int: ...

    @property
    def encoding(self) -> str: ...  # Zenoh encoding / MIME type: "application/cdr" or "application/json"

    def encode(self, message: T) -> bytes: ...

    def decode(self, payload: bytes, *, key: str) -> T: ...


def check_size(key: str, payload: bytes, max_bytes: int) -> None:
    """Refuse a payload longer than ``max_bytes`` before anything parses it."""
    if len(payload) > max_bytes:
        raise MessageRejected(key, f"payload of {len(payload)} B exceeds the limit of {max_bytes} B")


class Framed(Protocol):
    """A message with a ``std_msgs/Header`` frame id (PoseStamped, WrenchStamped, ...)."""

    @property
    def frame_id(self) -> str: ...


F = TypeVar("F", bound=Framed)


def _frame_mismatch(frame_id: str, expected: str) -> str | None:
    """Why a message in ``frame_id`` cannot be used where ``expected`` is, or None if it can."""
    if frame_id == expected:
        return None
    return f"frame {frame_id!r} where {expected!r} is expected"


@dataclass(frozen=True)
class Checked(Generic[M]):
    """``inner``, refusing a decoded message ``check`` finds unusable (it returns why, or None) with
    :class:`MessageRejected` (the subscriber counts and logs it); with ``on_encode``, refusing to encode
    such a message too (:class:`InvalidMessage`), so it never reaches the wire either."""

    inner: Codec[M]
    check: Callable[[M], str | None]
    on_encode: bool = False

    @property
    def type_name(self) -> str:
        return self.inner.type_name

    @property
    def max_bytes(self) -> int:
        return self.inner.max_bytes

    @property
    def encoding(self) -> str:
        return self.inner.encoding

    def encode(self, message: M) -> bytes:
        if self.on_encode:
            reason = self.check(message)
            if reason is not None:
                raise InvalidMessage(f"{self.type_name}: {reason}")
        return self.inner.encode(message)

    def decode(self, payload: bytes, *, key: str) -> M:
        message = self.inner.decode(payload, key=key)
        reason = self.check(message)
        if reason is not None:
            raise MessageRejected(key, reason)
        return message


def _frame_reason(message: Framed, *, expected: str) -> str | None:
    return _frame_mismatch(message.frame_id, expected)


def FrameChecked(inner: Codec[F], frame_id: str) -> Checked[F]:
    """``inner``, refusing a message whose header frame_id is not exactly ``frame_id``, decoding and encoding.

    No normalisation (no leading ``/`` stripped, no case folded) and no empty frame taken as "the default":
    a pose or wrench whose frame is not the one the consumer computes in would be used in the wrong frame.
    """
    return Checked(inner, functools.partial(_frame_reason, expected=frame_id), on_encode=True)
