"""The `dvrk` profile: the same services, no simulator, a real dVRK behind zenoh-bridge-ros2dds.

The test plays the bridge: ROS 2 CDR made by rosbags (an independent, maintained serialiser) on the
namespaced CRTK keys (`dvrk/MTMR/measured_js`, ...), at the dVRK's default 100 Hz. What the services
send back must decode, with rosbags, as the right ROS 2 types; guidance acts only while both arms
report ENABLED and homed.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest
import zenoh

from app.bus.cdr import typestore
from app.bus.schemas import GuidanceState, JsonCodec, Optimum
from app.control.guidance_machine import FaultKind
from app.grasp import GraspProblem
from app.kinematics.se3 import quaternion_xyzw_from_matrix
from app.models import build_mtm_model, load_mtm
from app.services.harness import HeadlessSystem
from app.services.settings import Settings

PREFIX = "dvrk"
SCENARIO = "sh26-port"
Q_MTM = np.radians([0.0, 20.0, 10.0, 0.0, 80.0, 0.0, 0.0])  # a comfortable MTM pose, inside its limits


class FakeBridge:
    """What zenoh-bridge-ros2dds would put on Zenoh for a dVRK: raw CDR samples of the CRTK topics."""

    def __init__(self, session: zenoh.Session, problem: GraspProblem) -> None:
        self.session = session
        self.store = typestore()
        self.problem = problem
        self.mtm_state = "ENABLED"
        self.homed = True
        T_bn = problem.stitch.T_base_needle_at(np.array(0.0))
        T_tip = T_bn @ problem.manifold.T_needle_tip(np.array([0.5, 0.0]))
        T_tip[:3, 3] -= 0.01 * T_tip[:3, 2]  # the tool 1 cm behind a grasp
        self.T_psm = T_tip
        self.q_psm = problem.kin.ik(T_tip).q
        self.T_world_needle = problem.stitch.T_world_needle(np.array(0.0))
        mtm = build_mtm_model(load_mtm())
        self.mtm_names = [mtm.names[i] for i in range(1, mtm.njoints)]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _header(self, frame_id: str) -> object:
        t = time.time_ns()
        Time = self.store.types["builtin_interfaces/msg/Time"]
        Header = self.store.types["std_msgs/msg/Header"]
        return Header(stamp=Time(sec=t // 10**9, nanosec=t % 10**9), frame_id=frame_id)

    def _put(self, key: str, typename: str, frame_id: str = "", **fields: object) -> None:
        msg = self.store.types[typename](header=self._header(frame_id), **fields)
        self.session.put(f"{PREFIX}/{key}", bytes(self.store.serialize_cdr(msg, typename)))

    def _pose(self, key: str, T: np.ndarray, frame_id: str) -> None:
        t = self.store.types
        q = quaternion_xyzw_from_matrix(T[:3, :3])
        pose = t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=T[0, 3], y=T[1, 3], z=T[2, 3]),
            orientation=t["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
        )
        self._put(key, "geometry_msgs/msg/PoseStamped", frame_id, pose=pose)

    def _joints(self, key: str, names: list[str], q: np.ndarray) -> None:
        zeros = np.zeros(len(names))
        self._put(key, "sensor_msgs/msg/JointState", name=names, position=q, velocity=zeros, effort=zeros)

    def _run(self) -> None:
        k = 0
        while not self._stop.wait(0.01):  # 100 Hz, the dVRK's default ROS rate
            self._joints("MTMR/measured_js", self.mtm_names, Q_MTM)
            self._joints("PSM1/measured_js", list(self.problem.kin.names), self.q_psm)
            self._pose("PSM1/measured_cp", self.T_psm, "PSM1_base")  # the dVRK's ReferenceFrame, "<arm>_base"
            self._pose("needle/measured_cp", self.T_world_needle, "world")
            if k % 10 == 0:
                for arm, state in (("MTMR", self.mtm_state), ("PSM1", "ENABLED")):
                    self._put(f"{arm}/operating_state", "crtk_msgs/msg/OperatingState",
                              state=state, is_homed=self.homed, is_busy=False)  # fmt: skip
            k += 1

    def __enter__(self) -> FakeBridge:
        self._thread.start()
        return self

    def __exit__(self, *_: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2)


@pytest.fixture(scope="module")
def dvrk_system() -> Iterator[HeadlessSystem]:
    # This test is about types and readiness, not the watchdog (tested in test_guidance_service): 10 periods
    # of the dVRK's 100 Hz (100 ms) keep a loaded test machine from tripping it between the bridge's samples.
    settings = Settings(scenario=SCENARIO, profile="dvrk", robot_prefix=PREFIX, stale_periods=10)
    with HeadlessSystem(settings) as system:
        assert "sim" not in system.launcher.services  # a real robot brings its own arms
        yield system


def _efforts(system: HeadlessSystem, count: int, timeout_s: float = 20.0) -> list[bytes]:
    got: list[bytes] = []
    done = threading.Event()

    def keep(sample: zenoh.Sample) -> None:
        got.append(sample.payload.to_bytes())
        if len(got) >= count:
            done.set()

    sub = system.session.declare_subscriber(f"{PREFIX}/MTMR/servo_jf", keep)
    try:
        done.wait(timeout_s)
    finally:
        sub.undeclare()
    return got


def test_guidance_commands_a_real_dvrk_in_ros2_types(dvrk_system: HeadlessSystem) -> None:
    problem = GraspProblem.from_name(SCENARIO)
    with FakeBridge(dvrk_system.session, problem):
        optimum = dvrk_system.wait_for(
            dvrk_system.keys.app.optimiser_optimum, JsonCodec(Optimum), lambda m: m.feasible, 60
        )
        assert optimum.T_psmbase_tip is not None
        state = dvrk_system.engage_guidance()
        assert state.distance_m is not None and state.distance_m > 0.0
        payloads = _efforts(dvrk_system, 20)
    assert len(payloads) >= 20
    store = typestore()
    for raw in payloads:
        assert raw[:4] == b"\x00\x01\x00\x00"  # CDR, little endian, as the bridge hands it to DDS
        msg = store.deserialize_cdr(raw, "sensor_msgs/msg/JointState")
        assert len(msg.effort) == 7 and np.all(np.isfinite(msg.effort))
        assert len(msg.position) == 0  # servo_jf carries efforts only


def test_no_guidance_while_the_master_is_not_enabled_and_homed(dvrk_system: HeadlessSystem) -> None:
    problem = GraspProblem.from_name(SCENARIO)
    with FakeBridge(dvrk_system.session, problem) as bridge:
        dvrk_system.engage_guidance()
        bridge.homed = False
        state = dvrk_system.wait_for(
            dvrk_system.keys.app.guidance_state,
            JsonCodec(GuidanceState),
            lambda m: m.fault_kind == FaultKind.NOT_READY and "homed=False" in (m.fault or ""),
            20.0,
        )
        assert state.fault_kind == FaultKind.NOT_READY and state.fault is not None and "MTM" in state.fault
        assert np.allclose(state.wrench, 0.0)
        bridge.homed = True
        bridge.mtm_state = "DISABLED"
        state = dvrk_system.wait_for(
            dvrk_system.keys.app.guidance_state,
            JsonCodec(GuidanceState),
            lambda m: m.fault_kind == FaultKind.NOT_READY and "DISABLED" in (m.fault or ""),
            20.0,
        )
        assert np.allclose(state.wrench, 0.0)
        bridge.mtm_state = "ENABLED"  # ready again: the cue comes back without a restart
        state = dvrk_system.wait_for(
            dvrk_system.keys.app.guidance_state, JsonCodec(GuidanceState), lambda m: m.fault is None and m.enabled, 20.0
        )
        assert state.distance_m is not None
