"""Header frames: each pose and wrench key accepts only its frame (RobotKeys.frame_of), refuses any other
with the typed error (counted by the subscriber), and the fast wrench decoder refuses what the general does."""

from __future__ import annotations

import numpy as np
import pytest
import zenoh

from app.bus.cdr import JOINT_STATE, POSE_STAMPED, WRENCH_STAMPED
from app.bus.cdr_stream import wrench_codec, wrench_stream
from app.bus.codec import FrameChecked
from app.bus.counters import MessageCounters
from app.bus.errors import InvalidKeyError, InvalidMessage, MessageRejected
from app.bus.keys import FRAMED_KEY_NAMES, ROBOT_KEY_TABLE, RobotKeys
from app.bus.messages import JointStateMsg, PoseMsg, Stamp, WrenchMsg
from app.bus.session import STATE, Received, declare_publisher, declare_subscriber
from tests.bus.conftest import Collector

STAMP = Stamp(1_797_000_000, 5)
KEY = "needle/measured_cp"


def _pose(frame_id: str) -> bytes:
    return POSE_STAMPED.encode(PoseMsg(STAMP, frame_id, np.array([0.01, 0.02, 0.03]), np.array([0, 0, 0, 1.0])))


def _wrench(frame_id: str) -> bytes:
    return WRENCH_STAMPED.encode(WrenchMsg.from_vector([1, 2, 3, 0.1, 0.2, 0.3], stamp=STAMP, frame_id=frame_id))


@pytest.mark.parametrize(
    ("keys", "expected"),
    [
        (
            RobotKeys(),
            {
                "psm_measured_cp": "PSM1_base", "psm_servo_cp": "PSM1_base", "mtm_measured_cp": "MTMR_base",
                "mtm_body_servo_cf": "MTMR_tip", "mtm_body_measured_cf": "MTMR_tip", "needle_measured_cp": "world",
            },
        ),
        (
            RobotKeys(prefix="dvrk", psm="PSM2", mtm="MTML", frames=(("mtm_body_measured_cf", ""),)),
            {
                "psm_measured_cp": "PSM2_base", "psm_servo_cp": "PSM2_base", "mtm_measured_cp": "MTML_base",
                "mtm_body_servo_cf": "MTML_tip", "mtm_body_measured_cf": "", "needle_measured_cp": "world",
            },
        ),
    ],
)  # fmt: skip
def test_every_pose_and_wrench_key_has_its_frame_from_the_arm_names(keys: RobotKeys, expected: dict[str, str]) -> None:
    assert keys.frames_all() == expected
    framed = {entry.name: entry.ros_type for entry in ROBOT_KEY_TABLE if entry.frame is not None}
    assert set(framed) == set(FRAMED_KEY_NAMES)  # every pose and wrench key, and nothing else
    assert all(ros_type.endswith(("PoseStamped", "WrenchStamped")) for ros_type in framed.values())
    assert {e.name for e in ROBOT_KEY_TABLE if e.ros_type.endswith(("PoseStamped", "WrenchStamped"))} == set(framed)


def test_a_frame_override_must_name_a_pose_or_wrench_key() -> None:
    with pytest.raises(InvalidKeyError, match="psm_measured_js"):
        RobotKeys(frames=(("psm_measured_js", "PSM1_base"),))  # type: ignore[arg-type]


def test_the_right_frame_is_accepted_and_any_other_or_none_refused_with_the_reason() -> None:
    codec = FrameChecked(POSE_STAMPED, "world")
    assert codec.decode(_pose("world"), key=KEY).frame_id == "world"
    for wrong in ("PSM1_base", "", "/world", "World"):
        with pytest.raises(MessageRejected) as refused:
            codec.decode(_pose(wrong), key=KEY)
        assert refused.value.key == KEY
        assert refused.value.reason == f"frame {wrong!r} where 'world' is expected"
    # A malformed payload is refused by the inner codec, for its own reason, before any frame is read.
    with pytest.raises(MessageRejected, match="malformed"):
        codec.decode(_pose("world")[:-3], key=KEY)


def test_a_message_in_another_frame_is_never_encoded() -> None:
    codec = FrameChecked(WRENCH_STAMPED, "MTMR_tip")
    message = WrenchMsg.from_vector([1, 2, 3, 0.1, 0.2, 0.3], stamp=STAMP, frame_id="MTMR_tip")
    assert codec.encode(message) == _wrench("MTMR_tip")
    with pytest.raises(InvalidMessage, match="frame '' where 'MTMR_tip' is expected"):
        codec.encode(WrenchMsg(STAMP, ""))


@pytest.mark.parametrize("wrong", ["MTML_tip", "MTMR_tiq", "", "MTMR_base", "/MTMR_tip"])
def test_the_fast_wrench_decoder_refuses_another_frame_as_the_checked_general_one(wrong: str) -> None:
    fast, general = wrench_codec("MTMR_tip"), FrameChecked(WRENCH_STAMPED, "MTMR_tip")
    payload = wrench_stream(wrong).encode(STAMP, np.arange(6.0))  # the stream's layout, another frame
    assert fast.stream.read(payload) is None  # the frame bytes differ from the template's: not read in place
    reasons = []
    for codec in (fast, general):
        with pytest.raises(MessageRejected) as refused:
            codec.decode(payload, key=KEY)
        reasons.append(refused.value.reason)
    assert reasons[0] == reasons[1] == f"frame {wrong!r} where 'MTMR_tip' is expected"
    right = wrench_stream("MTMR_tip").encode(STAMP, np.arange(6.0))
    assert fast.stream.read(right) is not None
    np.testing.assert_array_equal(fast.decode(right, key=KEY).as_vector(), np.arange(6.0))


def test_joint_states_are_not_frame_checked() -> None:
    # ROS leaves JointState's frame_id empty (joint space has no frame); a driver that names one is not refused.
    names = ("a", "b")
    for frame_id in ("", "PSM1_base"):
        payload = JOINT_STATE.encode(JointStateMsg(STAMP, names, np.zeros(2), frame_id=frame_id))
        assert JOINT_STATE.decode(payload, key="PSM1/measured_js").frame_id == frame_id


def test_a_subscriber_counts_and_survives_wrong_frames(client_a: zenoh.Session, client_b: zenoh.Session) -> None:
    counters = MessageCounters()
    received: Collector[Received[PoseMsg]] = Collector()
    codec = FrameChecked(POSE_STAMPED, RobotKeys().frame_of("needle_measured_cp"))
    with declare_subscriber(client_b, KEY, codec, received, counters=counters):
        publisher = declare_publisher(client_a, KEY, POSE_STAMPED, qos=STATE)
        assert publisher.wait_for_subscribers(5.0)
        for frame_id in ("PSM1_base", "", "world"):  # the subscriber handles them in order on one route
            publisher.put_bytes(_pose(frame_id))
        assert received.wait_for(1)
        publisher.close()
    assert [r.message.frame_id for r in received.items] == ["world"]
    counts = counters.get(KEY)
    assert (counts.accepted, counts.rejected) == (1, 2)
    assert counts.last_reason == "frame '' where 'world' is expected"
