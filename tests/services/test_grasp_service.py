"""The grasp service as a real process: accept within tolerance and run the stitch; refuse otherwise."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest

from app.bus.cdr import JOINT_STATE, POSE_STAMPED
from app.bus.messages import JointStateMsg, PoseMsg, Stamp
from app.bus.schemas import AcceptGrasp, GraspTaken, JsonCodec, StitchOutcome
from app.bus.session import STATE, declare_publisher
from app.grasp import GraspProblem
from app.optimiser import projected_gradient_descent
from app.services.harness import HeadlessSystem
from app.services.settings import Settings

SCENARIO = "sh26-port"


class RobotSide:
    """Plays the PSM and the needle tracker at 50 Hz: a tool pose held at a chosen grasp (plus an offset)."""

    def __init__(self, system: HeadlessSystem, problem: GraspProblem) -> None:
        robot = system.keys.robot
        self.problem = problem
        self.cp = declare_publisher(system.session, robot.psm_measured_cp, POSE_STAMPED, qos=STATE)
        self.js = declare_publisher(system.session, robot.psm_measured_js, JOINT_STATE, qos=STATE)
        self.needle = declare_publisher(system.session, robot.needle_measured_cp, POSE_STAMPED, qos=STATE)
        self.T_world_needle = problem.stitch.T_world_needle(np.array(0.0))
        self.T_base_tip = np.eye(4)
        self.q = np.zeros(6)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def hold_grasp(self, z: np.ndarray, offset_m: float = 0.0) -> None:
        T_base_needle = self.problem.stitch.T_base_needle_at(np.array(0.0))
        T = T_base_needle @ self.problem.manifold.T_needle_tip(z)
        T[:3, 3] += offset_m * T[:3, 2]  # back off along the approach
        self.q = self.problem.kin.ik(T).q
        self.T_base_tip = T

    def _run(self) -> None:
        while not self._stop.wait(0.02):
            stamp = Stamp.now()
            self.cp.put(PoseMsg.from_transform(self.T_base_tip, stamp=stamp, frame_id="PSM1_base"))
            self.js.put(JointStateMsg(stamp=stamp, name=tuple(self.problem.kin.names), position=self.q))
            self.needle.put(PoseMsg.from_transform(self.T_world_needle, stamp=stamp, frame_id="world"))

    def __enter__(self) -> RobotSide:
        self._thread.start()
        return self

    def __exit__(self, *_: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        for pub in (self.cp, self.js, self.needle):
            pub.close()


@pytest.fixture(scope="module")
def grasp_system() -> Iterator[HeadlessSystem]:
    with HeadlessSystem(Settings(scenario=SCENARIO), services=("grasp",)) as system:
        yield system


def _accept_and_wait(system: HeadlessSystem, predicate) -> GraspTaken:  # type: ignore[no-untyped-def]
    with system.expect(system.keys.app.grasp_taken, JsonCodec(GraspTaken), predicate) as taken:
        return system.command_until(
            system.keys.app.command("accept_grasp"),
            JsonCodec(AcceptGrasp),
            lambda: AcceptGrasp(stamp=time.time()),
            taken,
            every_s=0.5,
        )


def test_an_accepted_grasp_runs_the_stitch(grasp_system: HeadlessSystem) -> None:
    problem = GraspProblem.from_name(SCENARIO)
    z_star = projected_gradient_descent(problem.cost, [0.2, -0.4]).z
    with RobotSide(grasp_system, problem) as robot:
        robot.hold_grasp(z_star)
        with grasp_system.expect(grasp_system.keys.app.stitch_outcome, JsonCodec(StitchOutcome)) as outcome:
            taken = _accept_and_wait(grasp_system, lambda m: m.accepted)
            result = outcome.wait(30.0)
    np.testing.assert_allclose(taken.z, z_star, atol=1e-6)
    assert taken.position_residual_mm is not None and taken.position_residual_mm < 0.01
    assert taken.H is not None
    assert result.success and not result.joint_limit_hit
    assert result.max_tracking_error_m < 1e-4


def test_a_grasp_outside_the_capture_tolerance_is_refused_with_the_distance(grasp_system: HeadlessSystem) -> None:
    problem = GraspProblem.from_name(SCENARIO)
    with RobotSide(grasp_system, problem) as robot:
        robot.hold_grasp(np.array([0.3, 0.2]), offset_m=0.005)  # 5 mm back along the approach
        taken = _accept_and_wait(grasp_system, lambda m: not m.accepted)
    assert taken.position_residual_mm == pytest.approx(5.0, abs=0.5)
    assert taken.message is not None and "mm" in taken.message
