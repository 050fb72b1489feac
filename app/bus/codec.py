"""The decoder contract every payload type on the bus follows.

A codec turns one message type into bytes and back. ``decode`` never raises anything but
:class:`~app.bus.errors.MessageRejected`: bytes that are too many (checked first, before any parsing),
truncated, malformed, NaN-carrying or of the wrong type are all refused with a reason.
"""

from __future__ import annotations

from typing import Protocol, TypeVar

from app.bus.errors import MessageRejected

__all__ = ["DEFAULT_CDR_MAX_BYTES", "DEFAULT_JSON_MAX_BYTES", "Codec", "check_size"]

# The largest robot message is a 7-joint JointState of about 300 B; 64 KiB leaves room for long names.
DEFAULT_CDR_MAX_BYTES = 64 * 1024
# The largest JSON message is the cost map: 128 x 128 cells of about 20 characters each is about 330 KB.
DEFAULT_JSON_MAX_BYTES = 1024 * 1024

T = TypeVar("T")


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
