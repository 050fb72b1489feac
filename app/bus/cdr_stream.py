"""Preallocated CDR encoders for fixed-shape 1 kHz state streams, byte-identical to :mod:`app.bus.cdr`.

A 1 kHz publisher of seven state keys cannot afford rosbags' general serialiser (about 50 µs a
message here) plus the validation of a message dataclass each period. A stream of one key always has
the same joint names and frame id, so its CDR layout is fixed: only the stamp and the doubles change.
A :class:`CdrStream` lays the message out once by the CDR rules (4-byte encapsulation header, then
each primitive aligned to its size relative to the body), keeps the constant bytes as a template, and
each ``encode`` copies the template and writes the stamp and the doubles in place. Every stream
checks itself at construction against the reference codec (rosbags), so a layout error cannot reach
the wire; decoding stays with :mod:`app.bus.cdr`.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from app.bus.cdr import CDR_LE_HEADER, JOINT_STATE, POSE_STAMPED, WRENCH_STAMPED
from app.bus.errors import InvalidMessage
from app.bus.messages import JointStateMsg, PoseMsg, Stamp, WrenchMsg

__all__ = ["CdrStream", "joint_state_stream", "pose_stream", "wrench_stream"]

_HEADER = len(CDR_LE_HEADER)
_STAMP = struct.Struct("<iI")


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
