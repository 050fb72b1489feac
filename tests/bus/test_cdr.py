"""CDR: our encoding is byte-identical to rosbags' own, round-trips exactly and refuses bad payloads."""

from __future__ import annotations

import struct
from typing import Any

import numpy as np
import pytest
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from app.bus.cdr import (
    EMPTY,
    JOINT_STATE,
    OPERATING_STATE,
    POSE_STAMPED,
    STATE_COMMAND,
    STRING_STAMPED,
    TWIST_STAMPED,
    WRENCH_STAMPED,
    CdrCodec,
)
from app.bus.errors import InvalidMessage, MessageRejected
from app.bus.messages import (
    EmptyMsg,
    JointStateMsg,
    OperatingStateMsg,
    PoseMsg,
    Stamp,
    StringStampedMsg,
    TwistMsg,
    WrenchMsg,
)
from app.kinematics.se3 import make_transform, matrix_from_rpy

KEY = "PSM1/test"
STAMP = Stamp(1_797_000_000, 123_456_789)


def reference_store() -> Any:
    """An independent rosbags store with crtk_msgs registered from the upstream .msg text (as ROS builds it)."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    store.register(
        get_types_from_msg(
            "std_msgs/Header  header\nstring  state\nbool    is_homed\nbool    is_busy\n",
            "crtk_msgs/msg/OperatingState",
        )
    )
    store.register(
        get_types_from_msg("std_msgs/Header header\nstring\t        string\n", "crtk_msgs/msg/StringStamped")
    )
    return store


REF = reference_store()
T = REF.types


def ref_header(frame_id: str = "") -> Any:
    return T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=STAMP.sec, nanosec=STAMP.nanosec), frame_id=frame_id
    )


def v3(x: float, y: float, z: float) -> Any:
    return T["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)


def ref_joint_state(position: list[float]) -> Any:
    n = len(position)
    return T["sensor_msgs/msg/JointState"](
        header=ref_header("base"),
        name=[f"joint_{i}" for i in range(n)],
        position=np.array(position),
        velocity=np.arange(n, dtype=float) * 0.1,
        effort=np.array([], dtype=float),
    )


Q = [0.1, -0.2, 0.3, 0.9273618495495703]  # unit quaternion [x, y, z, w]


def ref_pose(x: float = 0.01, q: list[float] = Q) -> Any:
    return T["geometry_msgs/msg/PoseStamped"](
        header=ref_header("PSM1_base"),
        pose=T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=x, y=-0.02, z=-0.1),
            orientation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
        ),
    )


# (codec, our message, the same message built directly with rosbags)
CASES: list[tuple[CdrCodec[Any], Any, Any]] = [
    (
        JOINT_STATE,
        JointStateMsg(
            stamp=STAMP,
            name=tuple(f"joint_{i}" for i in range(7)),
            position=np.linspace(-1.0, 1.0, 7),
            velocity=np.arange(7) * 0.1,
            frame_id="base",
        ),
        ref_joint_state(list(np.linspace(-1.0, 1.0, 7))),
    ),
    (
        POSE_STAMPED,
        PoseMsg(stamp=STAMP, frame_id="PSM1_base", position=np.array([0.01, -0.02, -0.1]), quaternion_xyzw=np.array(Q)),
        ref_pose(),
    ),
    (
        TWIST_STAMPED,
        TwistMsg(stamp=STAMP, frame_id="w", linear=np.array([1.0, 2.0, 3.0]), angular=np.array([-0.1, 0.2, -0.3])),
        T["geometry_msgs/msg/TwistStamped"](
            header=ref_header("w"),
            twist=T["geometry_msgs/msg/Twist"](linear=v3(1.0, 2.0, 3.0), angular=v3(-0.1, 0.2, -0.3)),
        ),
    ),
    (
        WRENCH_STAMPED,
        WrenchMsg(stamp=STAMP, frame_id="tip", force=np.array([0.5, -1.5, 2.5]), torque=np.array([0.01, 0.02, 0.03])),
        T["geometry_msgs/msg/WrenchStamped"](
            header=ref_header("tip"),
            wrench=T["geometry_msgs/msg/Wrench"](force=v3(0.5, -1.5, 2.5), torque=v3(0.01, 0.02, 0.03)),
        ),
    ),
    (EMPTY, EmptyMsg(), T["std_msgs/msg/Empty"]()),
    (
        OPERATING_STATE,
        OperatingStateMsg(stamp=STAMP, state="ENABLED", is_homed=True, is_busy=False),
        T["crtk_msgs/msg/OperatingState"](header=ref_header(), state="ENABLED", is_homed=True, is_busy=False),
    ),
    (
        STRING_STAMPED,
        StringStampedMsg(stamp=STAMP, string="any text"),
        T["crtk_msgs/msg/StringStamped"](header=ref_header(), string="any text"),
    ),
    (
        STATE_COMMAND,
        StringStampedMsg(stamp=STAMP, string="enable"),
        T["crtk_msgs/msg/StringStamped"](header=ref_header(), string="enable"),
    ),
]
IDS = [f"{codec.type_name}-{i}" for i, (codec, _, _) in enumerate(CASES)]


def ref_bytes(codec: CdrCodec[Any], ref: Any) -> bytes:
    return bytes(REF.serialize_cdr(ref, codec.type_name))


def assert_same(a: Any, b: Any) -> None:
    """Field-by-field equality of two of our dataclasses (numpy arrays compared exactly)."""
    assert type(a) is type(b)
    for name in a.__dataclass_fields__:
        x, y = getattr(a, name), getattr(b, name)
        if isinstance(x, np.ndarray):
            np.testing.assert_array_equal(x, y)
        else:
            assert x == y, name


@pytest.mark.parametrize(("codec", "message", "ref"), CASES, ids=IDS)
def test_encoding_is_byte_identical_to_rosbags(codec: CdrCodec[Any], message: Any, ref: Any) -> None:
    payload = codec.encode(message)
    assert payload[:4] == b"\x00\x01\x00\x00"
    assert payload == ref_bytes(codec, ref)


@pytest.mark.parametrize(("codec", "message", "ref"), CASES, ids=IDS)
def test_decoding_rosbags_bytes_round_trips(codec: CdrCodec[Any], message: Any, ref: Any) -> None:
    decoded = codec.decode(ref_bytes(codec, ref), key=KEY)
    assert_same(decoded, message)
    assert codec.encode(decoded) == ref_bytes(codec, ref)


def test_joint_state_bytes_match_the_cdr_layout_by_hand() -> None:
    """Header, stamp, frame_id, then name/position/velocity/effort with 4- and 8-byte alignment (XCDR1)."""
    message = JointStateMsg(stamp=Stamp(1, 2), name=("a",), position=np.array([1.0]))
    expected = (
        b"\x00\x01\x00\x00"  # encapsulation: CDR little endian
        + struct.pack("<iI", 1, 2)  # stamp
        + struct.pack("<I", 1)
        + b"\x00"
        + b"\x00" * 3  # frame_id "" (length 1 with NUL), pad to 4
        + struct.pack("<II", 1, 2)
        + b"a\x00"
        + b"\x00" * 2  # name: 1 string "a", pad to 4
        + struct.pack("<I", 1)
        + struct.pack("<d", 1.0)  # position: 1 double, already 8-aligned
        + struct.pack("<I", 0)
        + struct.pack("<I", 0)  # velocity, effort: empty
    )
    assert JOINT_STATE.encode(message) == expected
    assert len(expected) == 52


def test_empty_is_the_header_and_one_placeholder_byte() -> None:
    assert EMPTY.encode(EmptyMsg()) == b"\x00\x01\x00\x00\x00"
    assert EMPTY.decode(b"\x00\x01\x00\x00\x00\x00\x00\x00", key=KEY) == EmptyMsg()  # DDS may pad to 4


def test_big_endian_samples_are_read() -> None:
    codec, message, ref = CASES[0]
    payload = bytes(REF.serialize_cdr(ref, codec.type_name, little_endian=False))
    assert payload[:2] == b"\x00\x00"
    assert_same(codec.decode(payload, key=KEY), message)


def test_pose_converts_to_and_from_a_transform() -> None:
    T_base_tip = make_transform(matrix_from_rpy(0.3, -0.4, 1.2), [0.01, 0.02, -0.12])
    pose = PoseMsg.from_transform(T_base_tip, stamp=STAMP, frame_id="PSM1_base")
    np.testing.assert_allclose(
        POSE_STAMPED.decode(POSE_STAMPED.encode(pose), key=KEY).to_transform(), T_base_tip, atol=1e-12
    )
    assert abs(np.linalg.norm(pose.quaternion_xyzw) - 1.0) < 1e-12


def test_half_turn_converts() -> None:
    """Half turns (w = 0) are where a naive matrix-to-quaternion conversion loses the signs of x, y, z."""
    q = np.array([0.0, 1.0, -1.0, 0.0]) / np.sqrt(2.0)  # 180 degrees about (y - z)/sqrt(2)
    T_half_turn = PoseMsg(stamp=STAMP, quaternion_xyzw=q).to_transform()
    np.testing.assert_allclose(PoseMsg.from_transform(T_half_turn, stamp=STAMP).to_transform(), T_half_turn, atol=1e-9)


def test_a_matrix_that_is_no_rotation_is_refused() -> None:
    with pytest.raises(InvalidMessage, match="rotation"):
        PoseMsg.from_transform(np.diag([2.0, 1.0, 1.0, 1.0]), stamp=STAMP)


def test_quaternion_order_is_xyzw() -> None:
    # 90 degrees about z: [x, y, z, w] = [0, 0, sin 45°, cos 45°].
    pose = PoseMsg.from_transform(make_transform(matrix_from_rpy(0.0, 0.0, np.pi / 2), [0, 0, 0]), stamp=STAMP)
    np.testing.assert_allclose(pose.quaternion_xyzw, [0.0, 0.0, np.sqrt(0.5), np.sqrt(0.5)], atol=1e-12)
    ros = REF.deserialize_cdr(POSE_STAMPED.encode(pose), "geometry_msgs/msg/PoseStamped")
    assert ros.pose.orientation.w == pytest.approx(np.sqrt(0.5))
    assert ros.pose.orientation.x == 0.0


def test_wrench_vector_order_is_force_then_torque() -> None:
    wrench = WrenchMsg.from_vector([1, 2, 3, 4, 5, 6], stamp=STAMP)
    np.testing.assert_array_equal(wrench.force, [1, 2, 3])
    np.testing.assert_array_equal(wrench.as_vector(), [1, 2, 3, 4, 5, 6])


def test_stamp_conversions_are_exact_in_nanoseconds() -> None:
    assert Stamp.from_ns(STAMP.to_ns()) == STAMP
    assert Stamp.from_seconds(1.5) == Stamp(1, 500_000_000)
    assert STAMP.to_seconds() == pytest.approx(1_797_000_000.123456789, abs=1e-6)


# ---------------------------------------------------------------------------------------------- rejection


@pytest.mark.parametrize(("codec", "message", "ref"), CASES, ids=IDS)
def test_every_truncation_is_rejected(codec: CdrCodec[Any], message: Any, ref: Any) -> None:
    payload = ref_bytes(codec, ref)
    for length in range(len(payload)):
        with pytest.raises(MessageRejected) as info:
            codec.decode(payload[:length], key=KEY)
        assert info.value.key == KEY


@pytest.mark.parametrize(("codec", "message", "ref"), CASES, ids=IDS)
def test_oversized_is_rejected_before_parsing(codec: CdrCodec[Any], message: Any, ref: Any) -> None:
    payload = ref_bytes(codec, ref)
    with pytest.raises(MessageRejected, match="exceeds the limit"):
        codec.with_max_bytes(len(payload) - 1).decode(payload, key=KEY)
    with pytest.raises(MessageRejected, match="exceeds the limit"):
        codec.decode(payload + b"\x00" * codec.max_bytes, key=KEY)


def test_trailing_garbage_is_rejected() -> None:
    codec, _, ref = CASES[0]
    with pytest.raises(MessageRejected, match="size mismatch"):
        codec.decode(ref_bytes(codec, ref) + b"\x00" * 8, key=KEY)


@pytest.mark.parametrize("header", [b"\x00\x06\x00\x00", b"\x00\x07\x00\x00", b"\x01\x01\x00\x00", b'{"v"'])
def test_unknown_encapsulation_is_rejected(header: bytes) -> None:
    codec, _, ref = CASES[0]
    with pytest.raises(MessageRejected, match="encapsulation header"):
        codec.decode(header + ref_bytes(codec, ref)[4:], key=KEY)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_joint_values_are_rejected(bad: float) -> None:
    payload = bytes(REF.serialize_cdr(ref_joint_state([0.0, bad, 0.0]), "sensor_msgs/msg/JointState"))
    with pytest.raises(MessageRejected, match="finite"):
        JOINT_STATE.decode(payload, key=KEY)


def test_non_finite_pose_and_wrench_are_rejected() -> None:
    pose = ref_pose(x=float("nan"))
    with pytest.raises(MessageRejected, match="finite"):
        POSE_STAMPED.decode(bytes(REF.serialize_cdr(pose, "geometry_msgs/msg/PoseStamped")), key=KEY)
    wrench = T["geometry_msgs/msg/WrenchStamped"](
        header=ref_header(), wrench=T["geometry_msgs/msg/Wrench"](force=v3(0, 0, float("inf")), torque=v3(0, 0, 0))
    )
    with pytest.raises(MessageRejected, match="finite"):
        WRENCH_STAMPED.decode(bytes(REF.serialize_cdr(wrench, "geometry_msgs/msg/WrenchStamped")), key=KEY)


def test_zero_quaternion_is_rejected() -> None:
    pose = ref_pose(q=[0.0, 0.0, 0.0, 0.0])
    with pytest.raises(MessageRejected, match="unit quaternion"):
        POSE_STAMPED.decode(bytes(REF.serialize_cdr(pose, "geometry_msgs/msg/PoseStamped")), key=KEY)


def test_joint_arrays_must_match_the_names() -> None:
    ref = ref_joint_state([0.0, 1.0, 2.0])
    ref.name = ["only_one"]
    with pytest.raises(MessageRejected, match="names"):
        JOINT_STATE.decode(bytes(REF.serialize_cdr(ref, "sensor_msgs/msg/JointState")), key=KEY)


def test_unknown_operating_state_and_state_command_are_rejected() -> None:
    state = T["crtk_msgs/msg/OperatingState"](header=ref_header(), state="ON_FIRE", is_homed=True, is_busy=False)
    with pytest.raises(MessageRejected, match="ON_FIRE"):
        OPERATING_STATE.decode(bytes(REF.serialize_cdr(state, "crtk_msgs/msg/OperatingState")), key=KEY)
    command = T["crtk_msgs/msg/StringStamped"](header=ref_header(), string="self_destruct")
    payload = bytes(REF.serialize_cdr(command, "crtk_msgs/msg/StringStamped"))
    assert STRING_STAMPED.decode(payload, key=KEY).string == "self_destruct"  # plain StringStamped: any text
    with pytest.raises(MessageRejected, match="self_destruct"):
        STATE_COMMAND.decode(payload, key=KEY)
    with pytest.raises(InvalidMessage):
        STATE_COMMAND.encode(StringStampedMsg(string="self_destruct"))


@pytest.mark.parametrize(
    ("source", "target"),
    [(POSE_STAMPED, JOINT_STATE), (JOINT_STATE, WRENCH_STAMPED), (WRENCH_STAMPED, POSE_STAMPED), (EMPTY, JOINT_STATE)],
)
def test_a_payload_of_another_type_is_rejected(source: CdrCodec[Any], target: CdrCodec[Any]) -> None:
    """CDR carries no type name, so only the layout can tell; these pairs differ in layout."""
    _, _, ref = next(case for case in CASES if case[0] is source)
    with pytest.raises(MessageRejected):
        target.decode(ref_bytes(source, ref), key=KEY)


@pytest.mark.parametrize(
    "build",
    [
        lambda: JointStateMsg(name=("a", "b"), position=np.array([1.0])),
        lambda: JointStateMsg(position=np.array([1.0, 2.0]), effort=np.array([1.0])),
        lambda: JointStateMsg(name=("a",), position=np.array([np.nan])),
        lambda: PoseMsg(position=np.array([0.0, 0.0])),
        lambda: PoseMsg(quaternion_xyzw=np.array([0.0, 0.0, 0.0, 2.0])),
        lambda: WrenchMsg.from_vector([0, 0, 0, 0, 0], stamp=STAMP),
        lambda: OperatingStateMsg(state="ON"),  # type: ignore[arg-type]
        lambda: Stamp(0, 1_000_000_000),
        lambda: Stamp(2**31, 0),
        lambda: StringStampedMsg(string="a\x00b"),
    ],
)
def test_invalid_messages_cannot_be_built(build) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(InvalidMessage):
        build()


def test_messages_are_immutable() -> None:
    message = JointStateMsg(name=("a",), position=np.array([1.0]))
    with pytest.raises(ValueError, match="read-only"):
        message.position[0] = 2.0
