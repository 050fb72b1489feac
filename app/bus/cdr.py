"""ROS 2 CDR encoding of the robot-facing messages, exactly as zenoh-bridge-ros2dds carries them.

A payload is the raw DDS sample: the 4-byte encapsulation header (``00 01 00 00``: plain CDR, little
endian) then the CDR body. Serialisation is rosbags' (its ROS 2 Humble type store, plus the two
``crtk_msgs`` types registered from their ``.msg`` definitions), so the bytes are those a ROS 2 node
sends. Each codec converts between rosbags' message objects and the dataclasses of
:mod:`app.bus.messages`, and its ``decode`` raises only :class:`~app.bus.errors.MessageRejected`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from typing import Any, ClassVar, Generic, TypeVar

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from app.bus.codec import DEFAULT_CDR_MAX_BYTES, check_size
from app.bus.errors import InvalidMessage, MessageRejected, NonFiniteRejected, NonFiniteValues
from app.bus.messages import (
    STATE_COMMANDS,
    EmptyMsg,
    JointStateMsg,
    OperatingStateMsg,
    PoseMsg,
    Stamp,
    StringStampedMsg,
    TwistMsg,
    WrenchMsg,
)

__all__ = [
    "CDR_LE_HEADER",
    "CRTK_MSG_DEFINITIONS",
    "EMPTY",
    "JOINT_STATE",
    "OPERATING_STATE",
    "POSE_STAMPED",
    "STATE_COMMAND",
    "STRING_STAMPED",
    "TWIST_STAMPED",
    "WRENCH_STAMPED",
    "CdrCodec",
    "typestore",
]

CDR_LE_HEADER = b"\x00\x01\x00\x00"  # encapsulation: representation CDR_LE, options 0
_ACCEPTED_REPRESENTATIONS = (b"\x00\x00", b"\x00\x01")  # CDR_BE, CDR_LE (XCDR2 is not what ROS 2 sends)

# crtk_msgs 1.x (collaborative-robotics/crtk_msgs), the two types the dVRK's CRTK interface uses here.
CRTK_MSG_DEFINITIONS: dict[str, str] = {
    "crtk_msgs/msg/OperatingState": "std_msgs/Header header\nstring state\nbool is_homed\nbool is_busy\n",
    "crtk_msgs/msg/StringStamped": "std_msgs/Header header\nstring string\n",
}


@cache
def typestore() -> Typestore:
    """The ROS 2 Humble type store with the crtk types registered (built once)."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    for name, text in CRTK_MSG_DEFINITIONS.items():
        store.register(get_types_from_msg(text, name))
    return store


M = TypeVar("M")


def _header(store: Typestore, stamp: Stamp, frame_id: str) -> Any:
    Time = store.types["builtin_interfaces/msg/Time"]
    Header = store.types["std_msgs/msg/Header"]
    return Header(stamp=Time(sec=stamp.sec, nanosec=stamp.nanosec), frame_id=frame_id)


def _stamp(header: Any) -> Stamp:
    return Stamp(int(header.stamp.sec), int(header.stamp.nanosec))


def _vec3(store: Typestore, values: np.ndarray) -> Any:
    return store.types["geometry_msgs/msg/Vector3"](x=float(values[0]), y=float(values[1]), z=float(values[2]))


def _xyz(v: Any) -> np.ndarray:
    return np.array([v.x, v.y, v.z], dtype=np.float64)


@dataclass(frozen=True)
class CdrCodec(Generic[M]):
    """Encode/decode one ROS 2 message type: ``to_ros``/``from_ros`` map our dataclass to rosbags' object."""

    type_name: str
    to_ros: Callable[[Typestore, M], Any]
    from_ros: Callable[[Any], M]
    max_bytes: int = DEFAULT_CDR_MAX_BYTES
    encoding: ClassVar[str] = "application/cdr"

    def with_max_bytes(self, max_bytes: int) -> CdrCodec[M]:
        return CdrCodec(self.type_name, self.to_ros, self.from_ros, max_bytes)

    def encode(self, message: M) -> bytes:
        """CDR bytes with the little-endian encapsulation header."""
        store = typestore()
        return bytes(store.serialize_cdr(self.to_ros(store, message), self.type_name))

    def decode(self, payload: bytes, *, key: str) -> M:
        """Our dataclass from a bridge payload; anything wrong raises :class:`MessageRejected`."""
        check_size(key, payload, self.max_bytes)
        if len(payload) < 4 or payload[:2] not in _ACCEPTED_REPRESENTATIONS:
            raise MessageRejected(
                key,
                f"not a CDR sample of {self.type_name}: the encapsulation header {payload[:4].hex(' ')!r} "
                "is not 00 01 00 00 (CDR little endian) or 00 00 00 00 (big endian)",
            )
        try:
            ros = typestore().deserialize_cdr(payload, self.type_name)
        except Exception as exc:  # rosbags raises SerdeError, but a hostile payload may reach other paths
            raise MessageRejected(key, f"malformed {self.type_name} ({len(payload)} B): {exc}") from exc
        try:
            return self.from_ros(ros)
        except NonFiniteValues as exc:
            raise NonFiniteRejected(key, f"invalid {self.type_name}: {exc}") from exc
        except InvalidMessage as exc:
            raise MessageRejected(key, f"invalid {self.type_name}: {exc}") from exc


def _joint_state_to_ros(store: Typestore, m: JointStateMsg) -> Any:
    return store.types["sensor_msgs/msg/JointState"](
        header=_header(store, m.stamp, m.frame_id),
        name=list(m.name),
        position=np.array(m.position, dtype=np.float64),
        velocity=np.array(m.velocity, dtype=np.float64),
        effort=np.array(m.effort, dtype=np.float64),
    )


def _joint_state_from_ros(r: Any) -> JointStateMsg:
    return JointStateMsg(
        stamp=_stamp(r.header),
        name=tuple(r.name),
        position=r.position,
        velocity=r.velocity,
        effort=r.effort,
        frame_id=r.header.frame_id,
    )


def _pose_to_ros(store: Typestore, m: PoseMsg) -> Any:
    t = store.types
    p, q = m.position, m.quaternion_xyzw
    pose = t["geometry_msgs/msg/Pose"](
        position=t["geometry_msgs/msg/Point"](x=float(p[0]), y=float(p[1]), z=float(p[2])),
        orientation=t["geometry_msgs/msg/Quaternion"](x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])),
    )
    return t["geometry_msgs/msg/PoseStamped"](header=_header(store, m.stamp, m.frame_id), pose=pose)


def _pose_from_ros(r: Any) -> PoseMsg:
    o = r.pose.orientation
    return PoseMsg(
        stamp=_stamp(r.header),
        frame_id=r.header.frame_id,
        position=_xyz(r.pose.position),
        quaternion_xyzw=np.array([o.x, o.y, o.z, o.w], dtype=np.float64),
    )


def _twist_to_ros(store: Typestore, m: TwistMsg) -> Any:
    t = store.types
    twist = t["geometry_msgs/msg/Twist"](linear=_vec3(store, m.linear), angular=_vec3(store, m.angular))
    return t["geometry_msgs/msg/TwistStamped"](header=_header(store, m.stamp, m.frame_id), twist=twist)


def _twist_from_ros(r: Any) -> TwistMsg:
    return TwistMsg(
        stamp=_stamp(r.header), frame_id=r.header.frame_id, linear=_xyz(r.twist.linear), angular=_xyz(r.twist.angular)
    )


def _wrench_to_ros(store: Typestore, m: WrenchMsg) -> Any:
    t = store.types
    wrench = t["geometry_msgs/msg/Wrench"](force=_vec3(store, m.force), torque=_vec3(store, m.torque))
    return t["geometry_msgs/msg/WrenchStamped"](header=_header(store, m.stamp, m.frame_id), wrench=wrench)


def _wrench_from_ros(r: Any) -> WrenchMsg:
    return WrenchMsg(
        stamp=_stamp(r.header), frame_id=r.header.frame_id, force=_xyz(r.wrench.force), torque=_xyz(r.wrench.torque)
    )


def _empty_to_ros(store: Typestore, m: EmptyMsg) -> Any:
    return store.types["std_msgs/msg/Empty"]()


def _empty_from_ros(r: Any) -> EmptyMsg:
    return EmptyMsg()


def _operating_state_to_ros(store: Typestore, m: OperatingStateMsg) -> Any:
    return store.types["crtk_msgs/msg/OperatingState"](
        header=_header(store, m.stamp, m.frame_id), state=m.state, is_homed=m.is_homed, is_busy=m.is_busy
    )


def _operating_state_from_ros(r: Any) -> OperatingStateMsg:
    return OperatingStateMsg(
        stamp=_stamp(r.header), state=r.state, is_homed=r.is_homed, is_busy=r.is_busy, frame_id=r.header.frame_id
    )


def _string_stamped_to_ros(store: Typestore, m: StringStampedMsg) -> Any:
    return store.types["crtk_msgs/msg/StringStamped"](header=_header(store, m.stamp, m.frame_id), string=m.string)


def _string_stamped_from_ros(r: Any) -> StringStampedMsg:
    return StringStampedMsg(stamp=_stamp(r.header), string=r.string, frame_id=r.header.frame_id)


def _state_command_from_ros(r: Any) -> StringStampedMsg:
    message = _string_stamped_from_ros(r)
    if message.string not in STATE_COMMANDS:
        raise InvalidMessage(f"state command {message.string!r} is not one of {', '.join(STATE_COMMANDS)}")
    return message


def _state_command_to_ros(store: Typestore, m: StringStampedMsg) -> Any:
    _state_command_from_ros(_string_stamped_to_ros(store, m))  # refuse to send an unknown command
    return _string_stamped_to_ros(store, m)


JOINT_STATE: CdrCodec[JointStateMsg] = CdrCodec(
    "sensor_msgs/msg/JointState", _joint_state_to_ros, _joint_state_from_ros
)
POSE_STAMPED: CdrCodec[PoseMsg] = CdrCodec("geometry_msgs/msg/PoseStamped", _pose_to_ros, _pose_from_ros)
TWIST_STAMPED: CdrCodec[TwistMsg] = CdrCodec("geometry_msgs/msg/TwistStamped", _twist_to_ros, _twist_from_ros)
WRENCH_STAMPED: CdrCodec[WrenchMsg] = CdrCodec("geometry_msgs/msg/WrenchStamped", _wrench_to_ros, _wrench_from_ros)
EMPTY: CdrCodec[EmptyMsg] = CdrCodec("std_msgs/msg/Empty", _empty_to_ros, _empty_from_ros)
OPERATING_STATE: CdrCodec[OperatingStateMsg] = CdrCodec(
    "crtk_msgs/msg/OperatingState", _operating_state_to_ros, _operating_state_from_ros
)
STRING_STAMPED: CdrCodec[StringStampedMsg] = CdrCodec(
    "crtk_msgs/msg/StringStamped", _string_stamped_to_ros, _string_stamped_from_ros
)
# ``state_command`` is a StringStamped restricted to the CRTK commands, both ways.
STATE_COMMAND: CdrCodec[StringStampedMsg] = CdrCodec(
    "crtk_msgs/msg/StringStamped", _state_command_to_ros, _state_command_from_ros
)
