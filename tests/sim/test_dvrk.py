"""The simulated dVRK without a bus: the arm controller's modes, the watchdog hold, the hand and teleoperation."""

from __future__ import annotations

import numpy as np
import pytest

from app.grasp import GraspProblem
from app.sim.dvrk import InvalidSimCommand, MtmMode, SimulatedDvrk


@pytest.fixture
def dvrk(exp1: GraspProblem) -> SimulatedDvrk:
    return SimulatedDvrk(exp1)


def test_free_arm_floats_and_teleoperation_starts_aligned(dvrk: SimulatedDvrk) -> None:
    first = dvrk.step()
    for _ in range(500):
        state = dvrk.step()
    assert state.mtm_mode is MtmMode.FREE and not state.mtm_in_hold
    np.testing.assert_allclose(state.q_mtm, first.q_mtm, atol=1e-9)
    assert state.teleoperation == "following"


def test_efforts_that_stop_leave_the_arm_holding(dvrk: SimulatedDvrk) -> None:
    for k in range(200):
        if k % 2 == 0:
            dvrk.command_efforts(dvrk.gravity() + np.array([0.4, 0, 0, 0, 0, 0, 0]))
        moving = dvrk.step()
    assert abs(moving.qd_mtm[0]) > 0.3
    for _ in range(400):  # the watchdog latches after 30 ms; the hold settles in about 0.3 s
        dvrk.step()
    settled = dvrk.step()
    for _ in range(500):
        state = dvrk.step()
    assert state.mtm_in_hold
    assert np.max(np.abs(state.q_mtm - settled.q_mtm)) < 1e-4


def test_bad_commands_raise_typed_errors(dvrk: SimulatedDvrk) -> None:
    with pytest.raises(InvalidSimCommand):
        dvrk.command_efforts(np.zeros(6))
    with pytest.raises(InvalidSimCommand):
        dvrk.command_body_wrench([0, 0, np.nan, 0, 0, 0])
    with pytest.raises(InvalidSimCommand):
        dvrk.hand_to_grasp([5.0, 0.0], reach_duration_s=1.0, gripper_rad=None)  # outside the grasp box


def test_hand_reaches_the_grasp_and_the_psm_arrives_there(dvrk: SimulatedDvrk) -> None:
    from app.sim.episode import psm_grasp_pose

    dvrk.step()
    dvrk.hand_to_grasp([0.5, 0.0], reach_duration_s=1.0, gripper_rad=0.8)
    for _ in range(2500):
        state = dvrk.step()
    T_target, _ = psm_grasp_pose(dvrk.problem, np.array([0.5, 0.0]), dvrk.T_base_needle)
    assert np.linalg.norm(state.T_psmbase_psmtip[:3, 3] - T_target[:3, 3]) < 2e-3
    assert state.gripper_rad == pytest.approx(0.8)


def test_direct_servo_cp_takes_the_psm_and_teleoperation_resumes(dvrk: SimulatedDvrk) -> None:
    start = dvrk.step().T_psmbase_psmtip
    target = start.copy()
    target[2, 3] -= 0.005
    dvrk.servo_cp(target)
    for _ in range(50):
        state = dvrk.step()
    assert state.teleoperation is None
    for _ in range(200):
        state = dvrk.step()
    assert state.teleoperation == "following"  # re-latched where the PSM is: no jump back
    np.testing.assert_allclose(state.T_psmbase_psmtip[:3, 3], target[:3, 3], atol=5e-4)
