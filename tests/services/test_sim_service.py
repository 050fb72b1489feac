"""The simulated dVRK service over a real bus: one service process, an embedded router, a client here.

Every wait is on an event (a liveliness token, a received sample, a condition on the newest sample)
with a generous timeout; the only timed windows are the measurements themselves (a rate over 1 s, a
hold over 0.5 s). The service process lives for the whole module, so tests that move the arms measure
changes relative to where they find them.
"""

from __future__ import annotations

import itertools
import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import pytest
import zenoh
from rosbags.typesys import Stores, get_typestore

from app.bus.cdr import EMPTY, JOINT_STATE, OPERATING_STATE, POSE_STAMPED, STATE_COMMAND, WRENCH_STAMPED, typestore
from app.bus.cdr_stream import joint_state_stream
from app.bus.errors import RemoteError
from app.bus.keys import AppKeys, RobotKeys
from app.bus.messages import EmptyMsg, JointStateMsg, Stamp, StringStampedMsg
from app.bus.schemas import SimHand
from app.bus.session import (
    EVENT,
    SERVO,
    declare_publisher,
    free_tcp_port,
    get_config,
    open_session,
    set_config,
    start_router,
    tcp_endpoint,
    wait_for_queryable,
    watch_alive,
)
from app.grasp import GraspProblem
from app.kinematics.se3 import quaternion_xyzw_from_matrix, transform_inverse
from app.models import build_mtm_model, load_mtm
from app.services.sim import HAND, _pose_values
from app.sim.episode import psm_grasp_pose

ROBOT, APP = RobotKeys(), AppKeys()
STARTUP_TIMEOUT_S = 60.0  # a cold start imports pinocchio and numba on a loaded 2-core machine
EVENT_TIMEOUT_S = 10.0


def _wait(predicate: Callable[[], bool], timeout_s: float = EVENT_TIMEOUT_S) -> bool:
    """Poll a condition on the newest samples (which zenoh's threads keep updating)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.005)
    return predicate()


class RawLatest:
    """The newest payload on a key, decoded only when read (decoding 7 kHz of CDR here would load the machine)."""

    def __init__(self, session: zenoh.Session, key: str, codec: Any) -> None:
        self.key, self.codec = key, codec
        self._payload: bytes | None = None
        self._arrived = threading.Event()
        self._subscriber = session.declare_subscriber(key, self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        self._payload = sample.payload.to_bytes()
        self._arrived.set()

    def get(self) -> Any:
        payload = self._payload
        return None if payload is None else self.codec.decode(payload, key=self.key)

    def wait(self, timeout_s: float) -> Any:
        self._arrived.wait(timeout_s)
        return self.get()

    def close(self) -> None:
        self._subscriber.undeclare()


@dataclass
class SimBus:
    session: zenoh.Session
    process: subprocess.Popen[bytes]
    log_path: Path
    latest: dict[str, RawLatest]
    alive: threading.Event

    def stream(self, name: str) -> RawLatest:
        """Subscribed on first use, so the rate is measured without seven other streams to forward."""
        if name not in self.latest:
            key, codec = STREAMS[name]
            self.latest[name] = RawLatest(self.session, key, codec)
        return self.latest[name]

    def newest(self, name: str) -> Any:
        message = self.stream(name).wait(EVENT_TIMEOUT_S)
        assert message is not None, f"no sample on {name}"
        return message

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")

    def rejected(self) -> int:
        value = get_config(self.session, APP, "sim", timeout_s=EVENT_TIMEOUT_S).values["rejected_messages"]
        assert isinstance(value, int)
        return value


STREAMS = {
    "mtm_js": (ROBOT.mtm_measured_js, JOINT_STATE),
    "mtm_cp": (ROBOT.mtm_measured_cp, POSE_STAMPED),
    "mtm_cf": (ROBOT.mtm_body_measured_cf, WRENCH_STAMPED),
    "gripper": (ROBOT.mtm_gripper_measured_js, JOINT_STATE),
    "psm_js": (ROBOT.psm_measured_js, JOINT_STATE),
    "psm_cp": (ROBOT.psm_measured_cp, POSE_STAMPED),
    "jaw": (ROBOT.psm_jaw_measured_js, JOINT_STATE),
    "needle": (ROBOT.needle_measured_cp, POSE_STAMPED),
    "mtm_state": (ROBOT.mtm_operating_state, OPERATING_STATE),
    "psm_state": (ROBOT.psm_operating_state, OPERATING_STATE),
}


@pytest.fixture(scope="module")
def sim(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SimBus]:
    endpoint = tcp_endpoint("127.0.0.1", free_tcp_port())
    log_path = tmp_path_factory.mktemp("sim") / "sim.log"
    env = {**os.environ, "NEEDLEGUIDE_SCENARIO": "paper-exp1", "NEEDLEGUIDE_STATE_RATE_HZ": "1000"}
    with start_router(endpoint), open_session(connect=endpoint) as session, log_path.open("wb") as log:
        alive = threading.Event()
        watcher = watch_alive(session, APP, lambda name, up: alive.set() if name == "sim" and up else None)
        latest = {"mtm_js": RawLatest(session, ROBOT.mtm_measured_js, JOINT_STATE)}
        process = subprocess.Popen(
            [sys.executable, "-m", "app.services.sim", "--connect", endpoint], stdout=log, stderr=log, env=env
        )
        try:
            assert alive.wait(STARTUP_TIMEOUT_S), "the sim service never declared its liveliness token"
            assert latest["mtm_js"].wait(STARTUP_TIMEOUT_S) is not None, "no MTM state"
            assert wait_for_queryable(session, APP.config_get("sim"), EVENT_TIMEOUT_S)
            yield SimBus(session, process, log_path, latest, alive)
        finally:
            process.terminate()
            try:
                process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait(timeout=20)
            for item in latest.values():
                item.close()
            watcher.undeclare()


def _q_mtm(sim: SimBus) -> np.ndarray:
    return np.array(sim.newest("mtm_js").position)


def _tip(sim: SimBus, name: str) -> np.ndarray:
    return np.array(sim.newest(name).position)


# ------------------------------------------------------------------------------------- publishing


def test_mtm_state_streams_in_order(sim: SimBus) -> None:
    # The rate itself is a benchmark figure (the machines are shared and noisy), not a test assert:
    # here the stream must flow and its stamps must only ever increase.
    stamps: list[int] = []
    enough = threading.Event()

    def keep(sample: zenoh.Sample) -> None:
        stamps.append(JOINT_STATE.decode(sample.payload.to_bytes(), key=ROBOT.mtm_measured_js).stamp.to_ns())
        if len(stamps) >= 200:
            enough.set()

    subscriber = sim.session.declare_subscriber(ROBOT.mtm_measured_js, keep)
    try:
        assert enough.wait(EVENT_TIMEOUT_S), f"only {len(stamps)} MTM states arrived"
    finally:
        subscriber.undeclare()
    assert all(b > a for a, b in itertools.pairwise(stamps)), "MTM states out of order or repeated"


def test_payloads_are_ros2_cdr_of_the_crtk_types(sim: SimBus) -> None:
    assert all(sim.stream(name).wait(EVENT_TIMEOUT_S) is not None for name in STREAMS), "a stream is silent"
    mtm, psm = sim.newest("mtm_js"), sim.newest("psm_js")
    assert len(mtm.name) == 7 and mtm.position.size == mtm.velocity.size == mtm.effort.size == 7
    assert len(psm.name) == 6 and psm.position.size == 6
    assert sim.newest("gripper").position.size == 1 and sim.newest("jaw").position.size == 1
    assert sim.newest("mtm_cp").frame_id == "MTMR_base" and sim.newest("psm_cp").frame_id == "PSM1_base"
    for arm in ("mtm_state", "psm_state"):
        assert sim.newest(arm).ready  # ENABLED and homed
    # The raw bytes, read by an independent rosbags store as a ROS 2 node would read them.
    types = {
        ROBOT.mtm_measured_js: "sensor_msgs/msg/JointState",
        ROBOT.psm_measured_js: "sensor_msgs/msg/JointState",
        ROBOT.mtm_measured_cp: "geometry_msgs/msg/PoseStamped",
        ROBOT.psm_measured_cp: "geometry_msgs/msg/PoseStamped",
        ROBOT.mtm_body_measured_cf: "geometry_msgs/msg/WrenchStamped",
        ROBOT.needle_measured_cp: "geometry_msgs/msg/PoseStamped",
    }
    raw: dict[str, bytes] = {}
    done = threading.Event()

    def keep(sample: zenoh.Sample) -> None:
        raw.setdefault(str(sample.key_expr), sample.payload.to_bytes())
        if len(raw) == len(types):
            done.set()

    subscribers = [sim.session.declare_subscriber(key, keep) for key in types]
    try:
        assert done.wait(EVENT_TIMEOUT_S), f"raw samples only on {sorted(raw)}"
    finally:
        for subscriber in subscribers:
            subscriber.undeclare()
    store = get_typestore(Stores.ROS2_HUMBLE)
    for key, payload in raw.items():
        assert payload[:4] == b"\x00\x01\x00\x00", key
        message: Any = store.deserialize_cdr(payload, types[key])
        assert message.header.stamp.sec > 1_700_000_000  # wall-clock stamps


def test_fast_quaternion_agrees_with_se3(rng: np.random.Generator) -> None:
    for _ in range(200):
        T = np.eye(4)
        T[:3, :3] = pin.exp3(rng.normal(size=3) * 2.0)
        q = quaternion_xyzw_from_matrix(T[:3, :3])
        np.testing.assert_allclose(_pose_values(T)[3:], q, atol=1e-12)


# ------------------------------------------------------------------------------------- MTM commands


class EffortSender:
    """Streams servo_jf = g(q) + extra at about 500 Hz from a thread, until stopped."""

    def __init__(self, sim: SimBus, extra_Nm: np.ndarray) -> None:
        self.sim, self.extra_Nm = sim, extra_Nm
        self.model = build_mtm_model(load_mtm())
        self.data = self.model.createData()
        self.publisher = declare_publisher(sim.session, ROBOT.mtm_servo_jf, JOINT_STATE, qos=SERVO)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self.stop.is_set():
            g = pin.computeGeneralizedGravity(self.model, self.data, _q_mtm(self.sim))
            self.publisher.put(JointStateMsg(stamp=Stamp.now(), effort=g + self.extra_Nm))
            time.sleep(0.002)

    def __enter__(self) -> EffortSender:
        self.thread.start()
        return self

    def __exit__(self, *_: object) -> None:
        self.stop.set()
        self.thread.join(timeout=5)
        self.publisher.close()


def _free(sim: SimBus) -> None:
    with declare_publisher(sim.session, ROBOT.mtm_free, EMPTY, qos=EVENT) as publisher:
        assert publisher.wait_for_subscribers(EVENT_TIMEOUT_S)
        publisher.put(EmptyMsg())


def _assert_holds(sim: SimBus, window_s: float = 0.5, tolerance_rad: float = 2e-3) -> None:
    # At rest for 50 ms, not just at the turning point of the latch's overshoot.
    still_since: list[float] = []

    def at_rest() -> bool:
        if float(np.linalg.norm(sim.newest("mtm_js").velocity)) > 5e-3:
            still_since.clear()
            return False
        still_since.append(time.monotonic())
        return still_since[-1] - still_since[0] > 0.05

    assert _wait(at_rest), "the MTM never came to rest"
    q0, deadline, worst = _q_mtm(sim), time.monotonic() + window_s, 0.0
    while time.monotonic() < deadline:
        worst = max(worst, float(np.max(np.abs(_q_mtm(sim) - q0))))
        time.sleep(0.01)
    assert worst < tolerance_rad, f"the MTM drifted {worst:.4f} rad while holding: {np.round(_q_mtm(sim) - q0, 4)}"


def test_servo_jf_moves_the_mtm_and_it_holds_when_efforts_stop(sim: SimBus) -> None:
    q0 = _q_mtm(sim)
    with EffortSender(sim, np.array([0.4, 0, 0, 0, 0, 0, 0])) as sender:
        assert sender.publisher.wait_for_subscribers(EVENT_TIMEOUT_S)
        assert _wait(lambda: abs(_q_mtm(sim)[0] - q0[0]) > 0.02), "servo_jf did not move joint 1"
    _assert_holds(sim)  # no effort for 30 ms: the watchdog holds


def test_nan_and_malformed_commands_are_rejected_and_the_service_keeps_running(sim: SimBus) -> None:
    before = sim.rejected()
    store = typestore()
    nan_efforts = store.types["sensor_msgs/msg/JointState"](
        header=store.types["std_msgs/msg/Header"](
            stamp=store.types["builtin_interfaces/msg/Time"](sec=1, nanosec=0), frame_id=""
        ),
        name=[], position=np.zeros(0), velocity=np.zeros(0), effort=np.array([0.1, np.nan, 0, 0, 0, 0, 0]),
    )  # fmt: skip
    with (
        declare_publisher(sim.session, ROBOT.mtm_servo_jf, JOINT_STATE, qos=EVENT) as jf,
        declare_publisher(sim.session, ROBOT.psm_servo_cp, POSE_STAMPED, qos=EVENT) as cp,
    ):
        assert jf.wait_for_subscribers(EVENT_TIMEOUT_S) and cp.wait_for_subscribers(EVENT_TIMEOUT_S)
        jf.put_bytes(bytes(store.serialize_cdr(nan_efforts, "sensor_msgs/msg/JointState")))
        jf.put(JointStateMsg(effort=np.zeros(6)))  # six efforts for a seven-joint arm
        cp.put_bytes(b"\x00\x01\x00\x00" + b"\xff" * 7)  # truncated
        cp.put_bytes(b"\x00\x01\x00\x00" + bytes(70 * 1024))  # oversized
        assert _wait(lambda: sim.rejected() >= before + 4), f"rejected {sim.rejected() - before} of 4"
    assert sim.process.poll() is None and sim.alive.is_set()
    assert "rejected message on 'MTMR/servo_jf'" in sim.log()
    # Still obeying: a valid effort stream moves the arm.
    q0 = _q_mtm(sim)
    with EffortSender(sim, np.array([-0.4, 0, 0, 0, 0, 0, 0])) as sender:
        assert sender.publisher.wait_for_subscribers(EVENT_TIMEOUT_S)
        assert _wait(lambda: abs(_q_mtm(sim)[0] - q0[0]) > 0.02), "valid servo_jf after NaN did not move the MTM"


def test_state_command_changes_the_operating_state(sim: SimBus) -> None:
    with declare_publisher(sim.session, ROBOT.mtm_state_command, STATE_COMMAND, qos=EVENT) as publisher:
        assert publisher.wait_for_subscribers(EVENT_TIMEOUT_S)
        publisher.put(StringStampedMsg(stamp=Stamp.now(), string="disable"))
        assert _wait(lambda: sim.newest("mtm_state").state == "DISABLED")
        publisher.put(StringStampedMsg(stamp=Stamp.now(), string="enable"))
        assert _wait(lambda: sim.newest("mtm_state").ready)


# ------------------------------------------------------------------------------------- the hand


def test_hand_command_moves_the_mtm_and_the_psm_follows(sim: SimBus) -> None:
    _free(sim)  # earlier tests left the MTM holding; a hand cannot drag a holding arm
    mtm0, psm0 = _tip(sim, "mtm_cp"), _tip(sim, "psm_cp")
    with declare_publisher(sim.session, APP.sim_hand, HAND, qos=EVENT) as hand:
        assert hand.wait_for_subscribers(EVENT_TIMEOUT_S)
        hand.put(SimHand(stamp=time.time(), z=(0.5, 0.0), reach_duration_s=1.0))
        assert _wait(lambda: bool(np.linalg.norm(_tip(sim, "mtm_cp") - mtm0) > 0.02)), "the hand did not move the MTM"
        assert _wait(lambda: bool(np.linalg.norm(_tip(sim, "psm_cp") - psm0) > 0.004)), "the PSM did not follow"
        assert np.linalg.norm(sim.newest("mtm_cf").force) > 0.0  # the hand's wrench is measured
        hand.put(SimHand(stamp=time.time()))  # let go


def test_a_grasp_after_a_needle_nudge_closes_on_the_needle_where_it_is(sim: SimBus) -> None:
    from app.bus.schemas import NeedleNudge, Reset
    from app.services.sim import NUDGE, RESET
    from app.sim.psm_sim import NEEDLE_WIRE_DIAMETER_M, jaw_contact_angle

    # paper-exp1 (the service's scenario here) holds the needle at the hinge: the jaws close to 0, not past it.
    grasp_distance_m = GraspProblem.from_name("paper-exp1").manifold.grasp_distance_m
    contact_rad = jaw_contact_angle(NEEDLE_WIRE_DIAMETER_M, grasp_distance_m)
    shift_m = np.array([0.003, -0.002, 0.0])  # 3.6 mm: the start pose is beyond the 2 mm capture tolerance
    with (
        declare_publisher(sim.session, APP.command("reset"), RESET, qos=EVENT) as reset,
        declare_publisher(sim.session, APP.command("needle_nudge"), NUDGE, qos=EVENT) as nudge,
        declare_publisher(sim.session, APP.sim_hand, HAND, qos=EVENT) as hand,
    ):
        for publisher in (reset, nudge, hand):
            assert publisher.wait_for_subscribers(EVENT_TIMEOUT_S)
        reset.put(Reset(stamp=time.time()))
        assert _wait(lambda: sim.newest("jaw").position[0] > 0.3), "no reset: the jaw did not open"
        start_m = _tip(sim, "needle")
        nudge.put(NeedleNudge(stamp=time.time(), translation_m=tuple(shift_m), rotation_rad=(0.0, 0.0, 0.0)))
        assert _wait(lambda: bool(np.allclose(_tip(sim, "needle") - start_m, shift_m, atol=1e-9))), "no nudge"
        hand.put(SimHand(stamp=time.time(), z=(0.5, 0.0), reach_duration_s=1.0))  # it pinches once there
        closed: list[tuple[float, float]] = []

        def jaw_settled_closed() -> bool:
            jaw = float(sim.newest("jaw").position[0])
            if jaw > 0.3 or (closed and abs(jaw - closed[0][1]) > 1e-9):
                closed.clear()
            if jaw <= 0.3:
                closed.append((time.monotonic(), jaw))
            return len(closed) > 1 and closed[-1][0] - closed[0][0] > 0.2

        assert _wait(jaw_settled_closed, timeout_s=30.0), "the jaw never settled closed"
        p_tool_m = _tip(sim, "psm_cp")
        hand.put(SimHand(stamp=time.time()))
    assert closed[-1][1] == pytest.approx(contact_rad, abs=1e-6), "the jaw closed past the needle: it missed it"
    problem = GraspProblem.from_name("paper-exp1")
    T_base_needle = problem.stitch.T_base_needle_at(0.0)
    T_world_moved = problem.stitch.T_world_needle(0.0)
    T_world_moved[:3, 3] += shift_m
    T_base_moved = transform_inverse(problem.stitch.T_world_base) @ T_world_moved
    grasp_moved, _ = psm_grasp_pose(problem, np.array([0.5, 0.0]), T_base_moved)
    grasp_start, _ = psm_grasp_pose(problem, np.array([0.5, 0.0]), T_base_needle)
    assert np.linalg.norm(p_tool_m - grasp_moved[:3, 3]) < 1e-3  # the hand aimed at the needle where it is now
    assert np.linalg.norm(p_tool_m - grasp_start[:3, 3]) > 3e-3


# ------------------------------------------------------------------------------------- config


def test_config_sets_the_scale_and_refuses_bad_values(sim: SimBus) -> None:
    config = set_config(sim.session, APP, "sim", {"teleoperation_scale": 0.3}, timeout_s=EVENT_TIMEOUT_S)
    assert config.values["teleoperation_scale"] == 0.3
    for bad in ({"teleoperation_scale": 5.0}, {"teleoperation_scale": True}, {"scenario": "x"}, {"nope": 1}):
        with pytest.raises(RemoteError):
            set_config(sim.session, APP, "sim", bad, timeout_s=EVENT_TIMEOUT_S)
    assert get_config(sim.session, APP, "sim", timeout_s=EVENT_TIMEOUT_S).values["teleoperation_scale"] == 0.3
    set_config(sim.session, APP, "sim", {"teleoperation_scale": 0.2}, timeout_s=EVENT_TIMEOUT_S)


def test_stream_encoders_match_rosbags() -> None:
    stream = joint_state_stream(["a", "bb", "ccc"], velocity=False)
    payload = stream.encode(Stamp(5, 6), np.arange(6.0))
    message = JOINT_STATE.decode(payload, key="x")
    assert message.name == ("a", "bb", "ccc") and message.velocity.size == 0
    np.testing.assert_array_equal(message.position, [0, 1, 2])
    np.testing.assert_array_equal(message.effort, [3, 4, 5])
    assert payload == JOINT_STATE.encode(
        JointStateMsg(Stamp(5, 6), ("a", "bb", "ccc"), np.array([0.0, 1, 2]), np.zeros(0), np.array([3.0, 4, 5]))
    )
