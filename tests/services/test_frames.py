"""Frames at the services: which frame each profile expects, the simulator publishes those, and a needle pose
in the wrong frame reaching the grasp service is refused, counted, not held, and the service keeps answering."""

from __future__ import annotations

import logging
from collections.abc import Iterator

import numpy as np
import pytest
import zenoh
from pydantic import ValidationError

from app.bus.cdr import POSE_STAMPED, WRENCH_STAMPED
from app.bus.codec import FrameChecked
from app.bus.messages import PoseMsg, Stamp
from app.bus.session import STATE, declare_publisher
from app.grasp import GraspProblem
from app.services.grasp import GraspReferee
from app.services.runtime import ServiceContext
from app.services.settings import Settings
from app.services.sim import StateStreams
from tests.services.referee import SCENARIO, running_referee, z_star
from tests.services.support import EVENT_TIMEOUT_S
from tests.services.test_run_stitch import Answers


@pytest.fixture(scope="module")
def referee(endpoint: str) -> Iterator[GraspReferee]:
    with running_referee(endpoint) as running:
        yield running


def test_the_dvrk_profile_takes_the_dvrks_unnamed_wrench_frame_and_settings_override_frames() -> None:
    sim, dvrk = Settings().bus_keys().robot, Settings(profile="dvrk").bus_keys().robot
    assert sim.frame_of("mtm_body_measured_cf") == "MTMR_tip"  # what the simulator publishes
    assert dvrk.frame_of("mtm_body_measured_cf") == ""  # a dVRK 2.x leaves that ReferenceFrame unset
    assert dvrk.frame_of("psm_measured_cp") == sim.frame_of("psm_measured_cp") == "PSM1_base"
    moved = Settings(profile="dvrk", psm="PSM2", frames={"needle_measured_cp": "camera"}).bus_keys().robot
    assert (moved.frame_of("psm_measured_cp"), moved.frame_of("needle_measured_cp")) == ("PSM2_base", "camera")
    with pytest.raises(ValidationError, match="psm_measured_js"):
        Settings(frames={"psm_measured_js": "PSM1_base"})


def test_the_simulator_publishes_every_pose_and_wrench_in_the_frame_its_subscribers_expect(
    client: zenoh.Session,
) -> None:
    settings = Settings(scenario=SCENARIO)
    keys = settings.bus_keys()
    ctx = ServiceContext(name="sim", settings=settings, session=client, keys=keys, log=logging.getLogger("sim"))
    psm_joints = [j.name for j in GraspProblem.from_name(SCENARIO).psm.joints]
    streams = StateStreams(ctx, [f"mtm_{i}" for i in range(1, 8)], psm_joints)
    try:
        stamp, pose, wrench = Stamp.now(), [0.01, 0.02, -0.1, 0.0, 0.0, 0.0, 1.0], np.arange(6.0)
        published = {
            "mtm_measured_cp": (streams.mtm_cp.encode(stamp, pose), POSE_STAMPED),
            "psm_measured_cp": (streams.psm_cp.encode(stamp, pose), POSE_STAMPED),
            "needle_measured_cp": (streams.needle_cp.encode(stamp, pose), POSE_STAMPED),
            "mtm_body_measured_cf": (streams.wrench.encode(stamp, wrench), WRENCH_STAMPED),
        }
        for name, (payload, general) in published.items():
            codec = FrameChecked(general, keys.robot.frame_of(name))  # type: ignore[arg-type]
            assert codec.decode(payload, key=name).frame_id == keys.robot.frame_of(name)
    finally:
        streams.close()


def test_a_wrong_frame_needle_pose_is_refused_counted_not_held_and_the_service_keeps_answering(
    client: zenoh.Session, referee: GraspReferee
) -> None:
    key = referee.ctx.keys.robot.needle_measured_cp
    T_world_needle = referee.problem.stitch.T_world_needle(0.0)
    before = referee.ctx.counters.get(key)
    with declare_publisher(client, key, POSE_STAMPED, qos=STATE) as tracker:
        assert tracker.wait_for_subscribers(EVENT_TIMEOUT_S)
        for frame_id in ("PSM1_base", ""):  # a pose in the PSM's base, and one that names no frame
            tracker.put(PoseMsg.from_transform(np.eye(4), stamp=Stamp.now(), frame_id=frame_id))
        tracker.put(PoseMsg.from_transform(T_world_needle, stamp=Stamp.now(), frame_id="world"))
        # One route, one subscriber thread: when the world-frame pose is held, the two before it were handled.
        held = referee._needle.wait(EVENT_TIMEOUT_S)
    assert held is not None and held.message.frame_id == "world"
    np.testing.assert_allclose(held.message.to_transform(), T_world_needle, atol=1e-9)  # never the refused eye(4)
    counts = referee.ctx.counters.get(key)
    assert (counts.accepted - before.accepted, counts.rejected - before.rejected) == (1, 2)
    assert counts.last_reason == "frame '' where 'world' is expected"
    answers = Answers(client, referee)
    try:
        z = z_star(referee.problem)
        answers.send("after-wrong-frames", (float(z[0]), float(z[1])))
        outcome = answers.outcome("after-wrong-frames")
    finally:
        answers.close()
    assert outcome.kind == "preview" and outcome.z == (float(z[0]), float(z[1]))


def test_the_teleoperation_registration_is_a_unit_quaternion_or_learned() -> None:
    """``teleoperation_registration_xyzw`` (R_c of eq. 18, a dVRK console's registration): unset, the
    guidance and the dashboard learn it at their first coupling; set, it must be a finite unit quaternion."""
    assert Settings().teleoperation_registration() is None
    half = np.sqrt(0.5)
    R = Settings(teleoperation_registration_xyzw=(0.0, 0.0, half, half)).teleoperation_registration()
    assert R is not None
    np.testing.assert_allclose(R, [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], atol=1e-12)
    for bad in ((0.0, 0.0, 0.0, 2.0), (float("nan"), 0.0, 0.0, 1.0), (0.0, 0.0, 0.0, 0.0)):
        with pytest.raises(ValidationError, match="unit quaternion"):
            Settings(teleoperation_registration_xyzw=bad)


def test_the_dashboard_rate_is_a_setting_within_its_bounds() -> None:
    from app.dashboard.service import MAX_RATE_HZ, MIN_RATE_HZ

    assert Settings(dashboard_rate_hz=MIN_RATE_HZ).dashboard_rate_hz == MIN_RATE_HZ
    for bad in (MIN_RATE_HZ - 1.0, MAX_RATE_HZ + 1.0, float("nan")):
        with pytest.raises(ValidationError, match="dashboard_rate_hz"):
            Settings(dashboard_rate_hz=bad)
