"""Property tests: whatever bytes arrive, a decoder returns a valid message or raises MessageRejected."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.bus.cdr import JOINT_STATE, POSE_STAMPED, WRENCH_STAMPED
from app.bus.cdr_stream import wrench_codec, wrench_stream
from app.bus.codec import FrameChecked
from app.bus.errors import MessageRejected
from app.bus.keys import RobotKeys
from app.bus.messages import ROTATION_TOLERANCE, JointStateMsg, PoseMsg, Stamp, WrenchMsg
from app.bus.schemas import CommandCodec, GuidanceState, JsonCodec
from tests.bus.test_cdr import CASES, ref_bytes

FUZZ = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
CODECS = [case[0] for case in CASES] + [JsonCodec(GuidanceState), CommandCodec()]
KEYS = ["MTMR/measured_js", "needleguide/command/gains", "needleguide/command/nope"]


def decode_or_reject(codec: Any, payload: bytes, key: str) -> Any:
    try:
        return codec.decode(payload, key=key)
    except MessageRejected as exc:
        assert exc.key == key
        assert exc.reason
        return None


@FUZZ
@given(index=st.integers(0, len(CODECS) - 1), payload=st.binary(max_size=600), key=st.sampled_from(KEYS))
def test_random_bytes_never_escape_the_contract(index: int, payload: bytes, key: str) -> None:
    decode_or_reject(CODECS[index], payload, key)


@FUZZ
@given(index=st.integers(0, len(CASES) - 1), data=st.data())
def test_corrupted_valid_samples_never_escape_the_contract(index: int, data: st.DataObject) -> None:
    codec, _, ref = CASES[index]
    payload = bytearray(ref_bytes(codec, ref))
    for _ in range(data.draw(st.integers(1, 4))):
        position = data.draw(st.integers(0, len(payload) - 1))
        payload[position] = data.draw(st.integers(0, 255))
    decoded = decode_or_reject(codec, bytes(payload), "k")
    if decoded is not None:  # whatever got through is a valid, finite message
        for value in decoded.__dataclass_fields__:
            field = getattr(decoded, value)
            if isinstance(field, np.ndarray):
                assert np.all(np.isfinite(field))


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@FUZZ
@given(
    positions=st.lists(finite, max_size=8),
    sec=st.integers(-(2**31), 2**31 - 1),
    nanosec=st.integers(0, 999_999_999),
)
def test_joint_state_round_trips_exactly(positions: list[float], sec: int, nanosec: int) -> None:
    message = JointStateMsg(
        stamp=Stamp(sec, nanosec), name=tuple(f"j{i}" for i in range(len(positions))), position=np.array(positions)
    )
    decoded = JOINT_STATE.decode(JOINT_STATE.encode(message), key="k")
    assert decoded.stamp == message.stamp
    assert decoded.name == message.name
    np.testing.assert_array_equal(decoded.position, message.position)


@FUZZ
@given(
    wrench=st.tuples(*[finite] * 6),
    distance=st.floats(0, 1e6),
    enabled=st.booleans(),
    fault=st.none() | st.text(max_size=40),
)
def test_guidance_state_round_trips(wrench: Any, distance: float, enabled: bool, fault: str | None) -> None:
    codec = JsonCodec(GuidanceState)
    state = GuidanceState(
        stamp=1.0, seq=7, enabled=enabled, fault=fault, wrench=wrench, distance_m=distance, force_cap_N=3.0,
        torque_cap_Nm=0.1,
    )  # fmt: skip
    assert codec.decode(codec.encode(state), key="k") == state


@FUZZ
@given(q=st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda q: math.hypot(*q) > 0.1))
def test_pose_transform_round_trip(q: list[float]) -> None:
    unit = np.array(q) / np.linalg.norm(q)
    pose = PoseMsg(stamp=Stamp(), position=np.array([0.1, 0.2, 0.3]), quaternion_xyzw=unit)
    again = PoseMsg.from_transform(pose.to_transform(), stamp=Stamp())
    np.testing.assert_allclose(again.to_transform(), pose.to_transform(), atol=ROTATION_TOLERANCE)
    assert POSE_STAMPED.decode(POSE_STAMPED.encode(pose), key="k").quaternion_xyzw.tolist() == unit.tolist()


FRAMES = RobotKeys().frames_all()
POSE = np.array([0.1, 0.2, 0.3, 0.0, 0.0, 0.0, 1.0])
# (codec as the key's subscribers decode it, expected frame, payload in a given frame); the fast wrench decoder
# gets payloads of its stream's layout, so a frame of the template's length is compared in place.
FRAMED: list[tuple[Any, str, Any]] = [
    (
        FrameChecked(POSE_STAMPED, FRAMES["psm_measured_cp"]),
        FRAMES["psm_measured_cp"],
        lambda f: POSE_STAMPED.encode(PoseMsg(Stamp(1, 2), f, POSE[:3], POSE[3:])),
    ),
    (
        FrameChecked(POSE_STAMPED, FRAMES["needle_measured_cp"]),
        FRAMES["needle_measured_cp"],
        lambda f: POSE_STAMPED.encode(PoseMsg(Stamp(1, 2), f, POSE[:3], POSE[3:])),
    ),
    (
        FrameChecked(WRENCH_STAMPED, FRAMES["mtm_body_servo_cf"]),
        FRAMES["mtm_body_servo_cf"],
        lambda f: WRENCH_STAMPED.encode(WrenchMsg.from_vector(np.ones(6), stamp=Stamp(1, 2), frame_id=f)),
    ),
    (
        wrench_codec(FRAMES["mtm_body_measured_cf"]),
        FRAMES["mtm_body_measured_cf"],
        lambda f: wrench_stream(f).encode(Stamp(1, 2), np.ones(6)),
    ),
]
frame_text = st.text(st.characters(codec="utf-8", exclude_characters="\x00"), max_size=24)


@FUZZ
@given(index=st.integers(0, len(FRAMED) - 1), data=st.data())
def test_a_pose_or_wrench_is_accepted_in_its_keys_frame_only(index: int, data: st.DataObject) -> None:
    codec, expected, payload_in = FRAMED[index]
    near = ("", expected, "/" + expected, expected.lower(), expected.upper(), expected[:-1] + "X", "world", "PSM2_base")
    frame_id = data.draw(st.sampled_from(near) | frame_text)
    decoded = decode_or_reject(codec, payload_in(frame_id), "k")
    assert (decoded is not None) == (frame_id == expected), frame_id
    if decoded is not None:
        assert decoded.frame_id == expected
