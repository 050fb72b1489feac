"""Our side of the ROS 2 messages: small typed, validated, immutable dataclasses.

Constructing one checks it (lengths, finiteness, unit quaternion, known enum values) and raises
:class:`~app.bus.errors.InvalidMessage`; :mod:`app.bus.cdr` turns them into CDR bytes and back.
Quaternions are ``[x, y, z, w]`` (as ROS) everywhere; conversion to and from 4x4 transforms goes
through :mod:`app.kinematics.se3`, the one place that knows the order.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Final, Literal

import numpy as np
from numpy.typing import ArrayLike

from app.bus.errors import InvalidMessage, NonFiniteValues
from app.kinematics.se3 import Array, make_transform, matrix_from_quaternion_xyzw, quaternion_xyzw_from_matrix

__all__ = [
    "OPERATING_STATES",
    "QUATERNION_NORM_TOLERANCE",
    "ROTATION_TOLERANCE",
    "STATE_COMMANDS",
    "EmptyMsg",
    "JointStateMsg",
    "OperatingState",
    "OperatingStateMsg",
    "PoseMsg",
    "Stamp",
    "StateCommand",
    "StringStampedMsg",
    "TwistMsg",
    "WrenchMsg",
]

OperatingState = Literal["DISABLED", "ENABLED", "PAUSED", "FAULT"]
OPERATING_STATES: Final[tuple[OperatingState, ...]] = ("DISABLED", "ENABLED", "PAUSED", "FAULT")  # CRTK
StateCommand = Literal["enable", "disable", "pause", "resume", "home", "unhome"]
STATE_COMMANDS: Final[tuple[StateCommand, ...]] = ("enable", "disable", "pause", "resume", "home", "unhome")

# |‖q‖ - 1| allowed on the wire: float32 round trips upstream give ~1e-7; a zero quaternion is refused.
QUATERNION_NORM_TOLERANCE = 1e-3
# Largest entry error of R(q(R)) - R accepted when converting a transform; also refuses non-rotations.
ROTATION_TOLERANCE = 1e-6

_INT32_MAX = 2**31 - 1
_NS_PER_S = 1_000_000_000


def _vector(what: str, value: ArrayLike, length: int | None = None) -> Array:
    try:
        out = np.array(value, dtype=np.float64).reshape(-1) if np.ndim(value) <= 1 else None
    except (TypeError, ValueError) as exc:
        raise InvalidMessage(f"{what} must be a sequence of numbers: {exc}") from exc
    if out is None:
        raise InvalidMessage(f"{what} must be one-dimensional, got shape {np.shape(value)}")
    if length is not None and out.shape != (length,):
        raise InvalidMessage(f"{what} must have {length} entries, got {out.size}")
    if not np.all(np.isfinite(out)):
        raise NonFiniteValues(f"{what} must be finite (no NaN or inf), got {out.tolist()}")
    out.flags.writeable = False
    return out


def _text(what: str, value: Any) -> str:
    if not isinstance(value, str):
        raise InvalidMessage(f"{what} must be a string, got {type(value).__name__}")
    if "\x00" in value:
        raise InvalidMessage(f"{what} must not contain NUL characters")
    return value


@dataclass(frozen=True, slots=True, order=True)
class Stamp:
    """``builtin_interfaces/msg/Time``: whole seconds and nanoseconds since the UNIX epoch (wall clock)."""

    sec: int = 0
    nanosec: int = 0

    def __post_init__(self) -> None:
        if not (isinstance(self.sec, int) and -(2**31) <= self.sec <= _INT32_MAX):
            raise InvalidMessage(f"stamp.sec must be an int32, got {self.sec!r}")
        if not (isinstance(self.nanosec, int) and 0 <= self.nanosec < _NS_PER_S):
            raise InvalidMessage(f"stamp.nanosec must be in [0, 1e9), got {self.nanosec!r}")

    @classmethod
    def from_ns(cls, ns: int) -> Stamp:
        sec, nanosec = divmod(int(ns), _NS_PER_S)
        return cls(sec, nanosec)

    @classmethod
    def from_seconds(cls, seconds: float) -> Stamp:
        if not math.isfinite(seconds):
            raise NonFiniteValues(f"stamp must be finite, got {seconds!r}")
        return cls.from_ns(round(seconds * _NS_PER_S))

    @classmethod
    def now(cls) -> Stamp:
        return cls.from_ns(time.time_ns())

    def to_ns(self) -> int:
        return self.sec * _NS_PER_S + self.nanosec

    def to_seconds(self) -> float:
        return self.sec + self.nanosec * 1e-9


@dataclass(frozen=True, slots=True)
class JointStateMsg:
    """``sensor_msgs/msg/JointState``: each of position [rad or m], velocity and effort [N·m or N] is
    empty or has one entry per name (``servo_jf`` carries only efforts)."""

    stamp: Stamp = field(default_factory=Stamp)
    name: tuple[str, ...] = ()
    position: Array = field(default_factory=lambda: _vector("position", []))
    velocity: Array = field(default_factory=lambda: _vector("velocity", []))
    effort: Array = field(default_factory=lambda: _vector("effort", []))
    frame_id: str = ""

    def __post_init__(self) -> None:
        names = tuple(_text("joint name", n) for n in self.name)
        arrays = {k: _vector(k, getattr(self, k)) for k in ("position", "velocity", "effort")}
        nonempty = {what: array.size for what, array in arrays.items() if array.size}
        if names and any(size != len(names) for size in nonempty.values()):
            raise InvalidMessage(
                f"with {len(names)} names, position/velocity/effort must be empty or have {len(names)} "
                f"entries each, got {nonempty}"
            )
        if not names and len(set(nonempty.values())) > 1:
            raise InvalidMessage(f"position, velocity and effort lengths differ: {nonempty}")
        object.__setattr__(self, "name", names)
        object.__setattr__(self, "frame_id", _text("frame_id", self.frame_id))
        for what, array in arrays.items():
            object.__setattr__(self, what, array)


@dataclass(frozen=True, slots=True)
class PoseMsg:
    """``geometry_msgs/msg/PoseStamped``: position [m] and unit quaternion [x, y, z, w] of a frame
    expressed in ``frame_id``."""

    stamp: Stamp = field(default_factory=Stamp)
    frame_id: str = ""
    position: Array = field(default_factory=lambda: _vector("position", [0.0, 0.0, 0.0]))
    quaternion_xyzw: Array = field(default_factory=lambda: _vector("quaternion_xyzw", [0.0, 0.0, 0.0, 1.0]))

    def __post_init__(self) -> None:
        object.__setattr__(self, "frame_id", _text("frame_id", self.frame_id))
        object.__setattr__(self, "position", _vector("position", self.position, 3))
        q = _vector("quaternion_xyzw", self.quaternion_xyzw, 4)
        with np.errstate(over="ignore"):  # a hostile 1e308 component overflows to inf, which is refused
            norm = float(np.linalg.norm(q))
        if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
            raise InvalidMessage(
                f"quaternion_xyzw must be a unit quaternion (norm 1 ± {QUATERNION_NORM_TOLERANCE:g}), got norm {norm:g}"
            )
        object.__setattr__(self, "quaternion_xyzw", q)

    @classmethod
    def from_transform(cls, T: ArrayLike, *, stamp: Stamp, frame_id: str = "") -> PoseMsg:
        """From a 4x4 homogeneous transform ``T_frame_child``."""
        matrix = np.asarray(T, dtype=float)
        if matrix.shape != (4, 4):
            raise InvalidMessage(f"a transform must be 4x4, got shape {matrix.shape}")
        q = quaternion_xyzw_from_matrix(matrix[:3, :3])
        # Guard: never put a wrong orientation on the wire (a matrix that is no rotation, or a conversion
        # regression such as lost signs at half turns); refuse loudly rather than send it.
        error = (
            float(np.max(np.abs(matrix_from_quaternion_xyzw(q) - matrix[:3, :3]))) if np.all(np.isfinite(q)) else 1.0
        )
        if error > ROTATION_TOLERANCE:
            raise InvalidMessage(
                f"rotation could not be converted to a quaternion (reconstruction error {error:.2g}, "
                f"allowed {ROTATION_TOLERANCE:g}); is it a proper rotation matrix?"
            )
        return cls(stamp=stamp, frame_id=frame_id, position=matrix[:3, 3], quaternion_xyzw=q)

    def to_transform(self) -> Array:
        """The 4x4 homogeneous transform ``T_frame_child`` (quaternion normalised first)."""
        q = self.quaternion_xyzw / np.linalg.norm(self.quaternion_xyzw)
        return make_transform(matrix_from_quaternion_xyzw(q), self.position)


@dataclass(frozen=True, slots=True)
class TwistMsg:
    """``geometry_msgs/msg/TwistStamped``: linear [m/s] and angular [rad/s] velocity."""

    stamp: Stamp = field(default_factory=Stamp)
    frame_id: str = ""
    linear: Array = field(default_factory=lambda: _vector("linear", [0.0, 0.0, 0.0]))
    angular: Array = field(default_factory=lambda: _vector("angular", [0.0, 0.0, 0.0]))

    def __post_init__(self) -> None:
        object.__setattr__(self, "frame_id", _text("frame_id", self.frame_id))
        object.__setattr__(self, "linear", _vector("linear", self.linear, 3))
        object.__setattr__(self, "angular", _vector("angular", self.angular, 3))


@dataclass(frozen=True, slots=True)
class WrenchMsg:
    """``geometry_msgs/msg/WrenchStamped``: force [N] and torque [N·m] (``body/servo_cf`` is in tip axes)."""

    stamp: Stamp = field(default_factory=Stamp)
    frame_id: str = ""
    force: Array = field(default_factory=lambda: _vector("force", [0.0, 0.0, 0.0]))
    torque: Array = field(default_factory=lambda: _vector("torque", [0.0, 0.0, 0.0]))

    def __post_init__(self) -> None:
        object.__setattr__(self, "frame_id", _text("frame_id", self.frame_id))
        object.__setattr__(self, "force", _vector("force", self.force, 3))
        object.__setattr__(self, "torque", _vector("torque", self.torque, 3))

    @classmethod
    def from_vector(cls, wrench: ArrayLike, *, stamp: Stamp, frame_id: str = "") -> WrenchMsg:
        """From ``[fx, fy, fz, tx, ty, tz]`` in N and N·m."""
        w = _vector("wrench", wrench, 6)
        return cls(stamp=stamp, frame_id=frame_id, force=w[:3], torque=w[3:])

    def as_vector(self) -> Array:
        """``[fx, fy, fz, tx, ty, tz]`` in N and N·m."""
        return np.concatenate((self.force, self.torque))


@dataclass(frozen=True, slots=True)
class EmptyMsg:
    """``std_msgs/msg/Empty`` (CRTK ``hold`` and ``free``)."""


@dataclass(frozen=True, slots=True)
class OperatingStateMsg:
    """``crtk_msgs/msg/OperatingState``: one of :data:`OPERATING_STATES`, homed and busy flags."""

    stamp: Stamp = field(default_factory=Stamp)
    state: OperatingState = "DISABLED"
    is_homed: bool = False
    is_busy: bool = False
    frame_id: str = ""

    def __post_init__(self) -> None:
        if self.state not in OPERATING_STATES:
            raise InvalidMessage(f"operating state {self.state!r} is not one of {', '.join(OPERATING_STATES)}")
        for what in ("is_homed", "is_busy"):
            if not isinstance(getattr(self, what), bool):
                raise InvalidMessage(f"{what} must be a bool")
        object.__setattr__(self, "frame_id", _text("frame_id", self.frame_id))

    @property
    def ready(self) -> bool:
        """ENABLED and homed: the only state in which guidance may act (the dVRK's operating_state)."""
        return self.state == "ENABLED" and self.is_homed


@dataclass(frozen=True, slots=True)
class StringStampedMsg:
    """``crtk_msgs/msg/StringStamped`` (CRTK ``state_command``: one of :data:`STATE_COMMANDS`)."""

    stamp: Stamp = field(default_factory=Stamp)
    string: str = ""
    frame_id: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "string", _text("string", self.string))
        object.__setattr__(self, "frame_id", _text("frame_id", self.frame_id))
