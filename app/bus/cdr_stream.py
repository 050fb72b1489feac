"""Preallocated CDR encoders for fixed-shape 1 kHz state streams, byte-identical to :mod:`app.bus.cdr`.

A 1 kHz publisher of seven state keys cannot afford rosbags' general serialiser (about 50 µs a
message here) plus the validation of a message dataclass each period. A stream of one key always has
the same joint names and frame id, so its CDR layout is fixed: only the stamp and the doubles change.
A :class:`CdrStream` lays the message out once by the CDR rules (4-byte encapsulation header, then
each primitive aligned to its size relative to the body), keeps the constant bytes as a template, and
each ``encode`` copies the template and writes the stamp and the doubles in place. Every stream
checks itself at construction against the reference codec (rosbags), so a layout error cannot reach
the wire.

Receiving such a stream is the mirror image: :class:`StreamCodec` reads a payload that has exactly the
stream's layout (its length and, outside the stamp and the doubles, its bytes: names, frame id, array
lengths) in place with numpy, and hands every other payload to the general codec of :mod:`app.bus.cdr`.
What is accepted or refused, and why, stays the same; only the common case is faster (about 5 µs
against 25 µs for a 7-joint state here). A wrench stream is frame-checked (:class:`~app.bus.codec.FrameChecked`)
at no cost on the fast path: its frame id is among the template bytes compared in place, so a payload read
there carries the stream's frame, and any other frame takes the fallback, which refuses it.
"""

from __future__ import annotations

import functools
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Generic, TypeVar

import numpy as np
from numpy.typing import ArrayLike

from app.bus.cdr import CDR_LE_HEADER, JOINT_STATE, POSE_STAMPED, WRENCH_STAMPED
from app.bus.codec import Codec, FrameChecked, check_size
from app.bus.errors import InvalidMessage, MessageRejected, NonFiniteRejected, NonFiniteValues
from app.bus.messages import JointStateMsg, PoseMsg, Stamp, WrenchMsg

__all__ = [
    "CdrStream",
    "StreamCodec",
    "joint_state_codec",
    "joint_state_stream",
    "pose_stream",
    "wrench_codec",
    "wrench_stream",
]

_HEADER = len(CDR_LE_HEADER)
_STAMP = struct.Struct("<iI")
M = TypeVar("M")


class _Layout:
    """Builds the constant bytes of a CDR body and records where the variable doubles go."""

    def __init__(self) -> None:
        self.body = bytearray()
        self.blocks: list[tuple[int, int]] = []  # (byte offset in the payload, number of doubles)

    def _align(self, size: int) -> None:
        self.body.extend(b"\x00" * (-len(self.body) % size))

    def u32(self, value: int) -> None:
        self._align(4)
        self.body.extend(struct.pack("<I", value))

    def string(self, text: str) -> None:
        raw = text.encode()
        self.u32(len(raw) + 1)
        self.body.extend(raw + b"\x00")

    def doubles(self, count: int) -> None:
        if count:
            self._align(8)
            self.blocks.append((_HEADER + len(self.body), count))
            self.body.extend(b"\x00" * (8 * count))

    def stamp_and_frame(self, frame_id: str) -> None:
        self.body.extend(b"\x00" * _STAMP.size)  # sec, nanosec: written per message
        self.string(frame_id)


@dataclass(frozen=True)
class CdrStream:
    """Encodes one fixed-shape message: ``encode(stamp, values)`` with all the doubles in layout order."""

    type_name: str
    template: bytes
    blocks: tuple[tuple[int, int], ...]

    @property
    def size(self) -> int:
        """Number of doubles a message carries."""
        return sum(count for _, count in self.blocks)

    def encode(self, stamp: Stamp, values: ArrayLike) -> bytes:
        """CDR bytes (little-endian header) of the message with these doubles; NaN or inf is refused."""
        flat = np.asarray(values, dtype="<f8").reshape(-1)
        if flat.size != self.size:
            raise InvalidMessage(f"{self.type_name} stream carries {self.size} numbers, got {flat.size}")
        if not np.all(np.isfinite(flat)):
            raise InvalidMessage(f"{self.type_name} values must be finite (no NaN or inf)")
        buffer = bytearray(self.template)
        _STAMP.pack_into(buffer, _HEADER, stamp.sec, stamp.nanosec)
        start = 0
        for offset, count in self.blocks:
            buffer[offset : offset + 8 * count] = flat[start : start + count].tobytes()
            start += count
        return bytes(buffer)

    @functools.cached_property
    def constant_spans(self) -> tuple[tuple[int, int], ...]:
        """Byte ranges of the template every message of the stream repeats (all but the stamp and the doubles)."""
        variable = sorted([(_HEADER, _HEADER + _STAMP.size), *((o, o + 8 * n) for o, n in self.blocks)])
        spans, start = [], 0
        for begin, end in variable:
            if begin > start:
                spans.append((start, begin))
            start = end
        if start < len(self.template):
            spans.append((start, len(self.template)))
        return tuple(spans)

    def read(self, payload: bytes) -> tuple[int, int, np.ndarray] | None:
        """(sec, nanosec, the doubles in layout order) of a payload of exactly this layout, else None.

        Nothing is validated beyond the layout: the message built from the values checks them."""
        if len(payload) != len(self.template):
            return None
        template = self.template
        for begin, end in self.constant_spans:
            if payload[begin:end] != template[begin:end]:
                return None
        sec, nanosec = _STAMP.unpack_from(payload, _HEADER)
        blocks = [np.frombuffer(payload, dtype="<f8", count=n, offset=o) for o, n in self.blocks]
        values = blocks[0] if len(blocks) == 1 else np.concatenate(blocks)
        values.flags.writeable = False  # as a message's arrays are
        return sec, nanosec, values


@dataclass(frozen=True)
class StreamCodec(Generic[M]):
    """A codec for one fixed-layout stream: payloads of the stream's layout are read in place, every other
    one by ``fallback`` (the general codec), so the same payloads are accepted and refused for the same
    reasons. ``build(stamp, values)`` makes the message from the doubles (and validates it)."""

    stream: CdrStream
    fallback: Codec[M]
    build: Callable[[Stamp, np.ndarray], M] = field(repr=False)

    @property
    def type_name(self) -> str:
        return self.fallback.type_name

    @property
    def max_bytes(self) -> int:
        return self.fallback.max_bytes

    @property
    def encoding(self) -> str:
        return self.fallback.encoding

    def encode(self, message: M) -> bytes:
        return self.fallback.encode(message)

    def decode(self, payload: bytes, *, key: str) -> M:
        check_size(key, payload, self.max_bytes)
        read = self.stream.read(payload)
        if read is None:
            return self.fallback.decode(payload, key=key)
        sec, nanosec, values = read
        try:
            return self.build(Stamp(sec, nanosec), values)
        except NonFiniteValues as exc:
            raise NonFiniteRejected(key, f"invalid {self.type_name}: {exc}") from exc
        except InvalidMessage as exc:
            raise MessageRejected(key, f"invalid {self.type_name}: {exc}") from exc


def joint_state_codec(
    names: Sequence[str], *, position: bool = True, velocity: bool = True, effort: bool = True, frame_id: str = ""
) -> StreamCodec[JointStateMsg]:
    """``sensor_msgs/msg/JointState`` as :func:`joint_state_stream` lays it out, fast; any other, as JOINT_STATE."""
    stream = joint_state_stream(names, position=position, velocity=velocity, effort=effort, frame_id=frame_id)
    n, present, fixed_names = len(names), (position, velocity, effort), tuple(names)
    empty = np.zeros(0)
    empty.flags.writeable = False

    def build(stamp: Stamp, values: np.ndarray) -> JointStateMsg:
        arrays, start = [], 0
        for flag in present:
            arrays.append(values[start : start + n] if flag else empty)
            start += n if flag else 0
        if not np.all(np.isfinite(values)):  # refused by the constructor, with its reason
            return JointStateMsg(stamp, fixed_names, arrays[0], arrays[1], arrays[2], frame_id=frame_id)
        return _trusted(JointStateMsg, stamp=stamp, name=fixed_names, position=arrays[0], velocity=arrays[1],
                        effort=arrays[2], frame_id=frame_id)  # fmt: skip

    return StreamCodec(stream, JOINT_STATE, build)


def _trusted(kind: type[M], **fields: object) -> M:
    """A message whose constructor's checks the stream's layout already made: names, frame id and array
    lengths are the template's (built from a checked message), the doubles finite and read-only float64.
    Skips only the re-checking, which costs three times the decoding itself."""
    message = object.__new__(kind)
    for name, value in fields.items():
        object.__setattr__(message, name, value)
    return message


def wrench_codec(frame_id: str = "") -> StreamCodec[WrenchMsg]:
    """``geometry_msgs/msg/WrenchStamped`` in ``frame_id`` as :func:`wrench_stream` lays it out, fast; any other
    layout as WRENCH_STAMPED; a wrench in any other frame is refused (:class:`~app.bus.codec.FrameChecked`)."""

    def build(stamp: Stamp, v: np.ndarray) -> WrenchMsg:
        if not np.all(np.isfinite(v)):  # refused by the constructor, with its reason
            return WrenchMsg(stamp=stamp, frame_id=frame_id, force=v[:3], torque=v[3:])
        return _trusted(WrenchMsg, stamp=stamp, frame_id=frame_id, force=v[:3], torque=v[3:])

    return StreamCodec(wrench_stream(frame_id), FrameChecked(WRENCH_STAMPED, frame_id), build)


def _checked(stream: CdrStream, reference: bytes, example: ArrayLike) -> CdrStream:
    mine = stream.encode(Stamp(1_797_000_000, 123_456_789), example)
    if mine != reference:
        raise InvalidMessage(f"CDR stream layout of {stream.type_name} differs from rosbags' serialisation")
    return stream


def _example(count: int) -> np.ndarray:
    return np.linspace(-1.0, 1.0, count) * 0.7 if count else np.zeros(0)


def joint_state_stream(
    names: Sequence[str], *, position: bool = True, velocity: bool = True, effort: bool = True, frame_id: str = ""
) -> CdrStream:
    """``sensor_msgs/msg/JointState`` with these names; each of position/velocity/effort present or empty."""
    layout = _Layout()
    layout.stamp_and_frame(frame_id)
    layout.u32(len(names))
    for name in names:
        layout.string(name)
    present = (position, velocity, effort)
    for flag in present:
        layout.u32(len(names) if flag else 0)
        layout.doubles(len(names) if flag else 0)
    stream = CdrStream(JOINT_STATE.type_name, CDR_LE_HEADER + bytes(layout.body), tuple(layout.blocks))
    values = _example(stream.size)
    arrays, start = [], 0
    for flag in present:
        arrays.append(values[start : start + len(names)] if flag else np.zeros(0))
        start += len(names) if flag else 0
    message = JointStateMsg(
        Stamp(1_797_000_000, 123_456_789), tuple(names), arrays[0], arrays[1], arrays[2], frame_id=frame_id
    )
    reference = JOINT_STATE.encode(message)
    return _checked(stream, reference, values)


def pose_stream(frame_id: str = "") -> CdrStream:
    """``geometry_msgs/msg/PoseStamped``: values are ``[x, y, z, qx, qy, qz, qw]`` [m, -]."""
    layout = _Layout()
    layout.stamp_and_frame(frame_id)
    layout.doubles(7)
    stream = CdrStream(POSE_STAMPED.type_name, CDR_LE_HEADER + bytes(layout.body), tuple(layout.blocks))
    q = np.array([0.1, -0.2, 0.3, 0.9])
    values = np.concatenate(([0.01, -0.02, 0.03], q / np.linalg.norm(q)))
    reference = POSE_STAMPED.encode(PoseMsg(Stamp(1_797_000_000, 123_456_789), frame_id, values[:3], values[3:]))
    return _checked(stream, reference, values)


def wrench_stream(frame_id: str = "") -> CdrStream:
    """``geometry_msgs/msg/WrenchStamped``: values are ``[fx, fy, fz, tx, ty, tz]`` [N, N·m]."""
    layout = _Layout()
    layout.stamp_and_frame(frame_id)
    layout.doubles(6)
    stream = CdrStream(WRENCH_STAMPED.type_name, CDR_LE_HEADER + bytes(layout.body), tuple(layout.blocks))
    values = _example(6)
    reference = WRENCH_STAMPED.encode(
        WrenchMsg.from_vector(values, stamp=Stamp(1_797_000_000, 123_456_789), frame_id=frame_id)
    )
    return _checked(stream, reference, values)
