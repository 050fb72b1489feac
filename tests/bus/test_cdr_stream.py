"""Fixed-layout streams: the fast decoder accepts and refuses exactly what the general (rosbags) decoder does."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.bus.cdr import JOINT_STATE, WRENCH_STAMPED
from app.bus.cdr_stream import joint_state_codec, joint_state_stream, wrench_codec, wrench_stream
from app.bus.errors import MessageRejected
from app.bus.messages import JointStateMsg, Stamp, WrenchMsg

KEY = "MTMR/measured_js"
NAMES = ("outer_yaw", "shoulder_pitch", "elbow_pitch", "wrist_platform", "wrist_pitch", "wrist_yaw", "wrist_roll")
finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
stamps = st.builds(Stamp, st.integers(0, 2**31 - 1), st.integers(0, 999_999_999))


def _same_joint_state(a: JointStateMsg, b: JointStateMsg) -> None:
    assert (a.stamp, a.name, a.frame_id) == (b.stamp, b.name, b.frame_id)
    for field in ("position", "velocity", "effort"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))


def _outcome(codec: Any, payload: bytes) -> Any:
    try:
        return codec.decode(payload, key=KEY)
    except MessageRejected as exc:
        return exc.reason


@settings(max_examples=200, deadline=None)
@given(stamps, st.lists(finite, min_size=21, max_size=21))
def test_a_stream_message_decodes_as_the_general_decoder_reads_it(stamp: Stamp, values: list[float]) -> None:
    payload = joint_state_stream(NAMES).encode(stamp, values)
    fast = joint_state_codec(NAMES)
    assert fast.stream.read(payload) is not None  # the fast path was taken
    _same_joint_state(fast.decode(payload, key=KEY), JOINT_STATE.decode(payload, key=KEY))


def test_efforts_only_and_a_wrench_decode_as_the_general_decoder_reads_them() -> None:
    efforts = joint_state_stream(NAMES, position=False, velocity=False).encode(Stamp(5, 6), np.arange(7.0))
    fast = joint_state_codec(NAMES, position=False, velocity=False)
    _same_joint_state(fast.decode(efforts, key=KEY), JOINT_STATE.decode(efforts, key=KEY))
    wrench = wrench_stream("MTMR_tip").encode(Stamp(7, 8), [1.0, 2.0, 3.0, 0.1, 0.2, 0.3])
    got, ref = wrench_codec("MTMR_tip").decode(wrench, key=KEY), WRENCH_STAMPED.decode(wrench, key=KEY)
    assert isinstance(got, WrenchMsg) and (got.stamp, got.frame_id) == (ref.stamp, ref.frame_id)
    np.testing.assert_array_equal(got.as_vector(), ref.as_vector())


@pytest.mark.parametrize(
    "payload",
    [
        JOINT_STATE.encode(JointStateMsg(Stamp(1, 2), tuple(reversed(NAMES)), np.zeros(7), np.zeros(7), np.zeros(7))),
        JOINT_STATE.encode(JointStateMsg(Stamp(1, 2), NAMES, np.zeros(7), np.zeros(7), np.zeros(0))),
        JOINT_STATE.encode(JointStateMsg(Stamp(1, 2), NAMES, np.zeros(7), np.zeros(7), np.zeros(7), frame_id="x")),
    ],
    ids=["other names", "no efforts", "a frame id"],
)
def test_any_other_layout_goes_to_the_general_decoder(payload: bytes) -> None:
    fast = joint_state_codec(NAMES)
    assert fast.stream.read(payload) is None
    _same_joint_state(fast.decode(payload, key=KEY), JOINT_STATE.decode(payload, key=KEY))


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_values_are_refused_with_the_same_reason(bad: float) -> None:
    good = joint_state_stream(NAMES).encode(Stamp(1, 2), np.zeros(21))
    offset, _ = joint_state_stream(NAMES).blocks[1]
    payload = good[:offset] + np.float64(bad).tobytes() + good[offset + 8 :]  # the first velocity
    assert joint_state_codec(NAMES).stream.read(payload) is not None
    fast, general = _outcome(joint_state_codec(NAMES), payload), _outcome(JOINT_STATE, payload)
    assert isinstance(fast, str) and fast == general and "finite" in fast


def test_a_bad_stamp_truncation_and_oversize_are_refused_as_before() -> None:
    good = joint_state_stream(NAMES).encode(Stamp(1, 2), np.zeros(21))
    bad_stamp = good[:8] + (2_000_000_000).to_bytes(4, "little") + good[12:]  # nanosec beyond 1e9
    for payload in (bad_stamp, good[:-3], good + b"\x00" * 8):
        fast, general = _outcome(joint_state_codec(NAMES), payload), _outcome(JOINT_STATE, payload)
        assert isinstance(fast, str) and isinstance(general, str)
    oversized = joint_state_codec(NAMES).decode
    with pytest.raises(MessageRejected, match="exceeds"):
        oversized(b"\x00\x01\x00\x00" + b"\x00" * (JOINT_STATE.max_bytes + 1), key=KEY)


def test_a_non_finite_wrench_is_refused_with_the_same_reason() -> None:
    stream = wrench_stream("MTMR_tip")
    good = stream.encode(Stamp(1, 2), np.zeros(6))
    offset, _ = stream.blocks[0]
    payload = good[: offset + 8] + np.float64(math.nan).tobytes() + good[offset + 16 :]  # fy
    fast, general = _outcome(wrench_codec("MTMR_tip"), payload), _outcome(WRENCH_STAMPED, payload)
    assert isinstance(fast, str) and fast == general and "finite" in fast
