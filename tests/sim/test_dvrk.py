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


def test_a_grasp_after_a_needle_move_closes_on_the_needle_where_it_is(exp1: GraspProblem) -> None:
    """The jaws close on the needle's pose now: a hand aimed after the move holds it, one aimed before misses."""
    held = {}
    for aimed in ("after the move", "before the move"):
        dvrk = SimulatedDvrk(exp1)
        dvrk.step()
        T_moved = dvrk.T_base_needle.copy()
        T_moved[:3, 3] += [0.003, -0.002, 0.0]  # 3.6 mm: beyond the 2 mm capture tolerance
        if aimed == "after the move":
            dvrk.move_needle(T_moved)
        dvrk.hand_to_grasp([0.5, 0.0], reach_duration_s=1.0, gripper_rad=None)  # the hand closes once there
        if aimed == "before the move":
            dvrk.move_needle(T_moved)
        for _ in range(3000):
            state = dvrk.step()
        assert dvrk.hand_arrived
        held[aimed] = state.holding_needle
        if state.holding_needle:
            assert state.jaw_rad == pytest.approx(dvrk.psm.needle_release_angle(), abs=1e-6)  # stopped on the wire
    assert held == {"after the move": True, "before the move": False}
    with pytest.raises(InvalidSimCommand):
        dvrk.move_needle(np.full((4, 4), np.nan))


@pytest.mark.parametrize("psm_rate_hz", [250.0, 100.0])
def test_a_sub_rated_psm_follows_teleoperation_as_the_1khz_one(exp1: GraspProblem, psm_rate_hz: float) -> None:
    """Teleoperation and the PSM every n periods: the MTM is untouched, and the PSM tip stays within the distance
    it travels in 2 (n - 1) periods (its target sampled up to n - 1 periods late, its state held n - 1 more) plus
    the difference of the two CLIK lags v (1/K' - 1/K), then ends on the same pose."""
    fine, coarse = SimulatedDvrk(exp1, psm_rate_hz=1000.0), SimulatedDvrk(exp1, psm_rate_hz=psm_rate_hz)
    n = coarse.psm_every
    assert n == round(1000.0 / psm_rate_hz) and fine.psm_every == 1
    for dvrk in (fine, coarse):
        dvrk.step()
        dvrk.hand_to_grasp([0.5, 0.0], reach_duration_s=1.0, gripper_rad=0.8)
    p_fine, p_coarse = [], []
    for _ in range(2500):
        a, b = fine.step(), coarse.step()
        np.testing.assert_array_equal(a.q_mtm, b.q_mtm)  # the 1 kHz part does not see the PSM's rate
        p_fine.append(a.T_psmbase_psmtip[:3, 3])
        p_coarse.append(b.T_psmbase_psmtip[:3, 3])
    p_fine_m, p_coarse_m = np.array(p_fine), np.array(p_coarse)
    speed = float(np.max(np.linalg.norm(np.diff(p_fine_m, axis=0), axis=1))) / 1e-3
    assert speed > 0.01  # the reach moved the tool fast enough for the bound to mean something
    dt = 1e-3
    lag_s = 1.0 / coarse.psm.options.gain_per_s - 1.0 / fine.psm.options.gain_per_s
    bound_m = speed * (2 * (n - 1) * dt + lag_s)
    gap_m = np.linalg.norm(p_fine_m - p_coarse_m, axis=1)
    assert gap_m.max() < bound_m
    assert gap_m.max() > 0.1 * bound_m  # and the sub-rated PSM is really a different one
    assert gap_m[-1] < 1e-5
    assert b.jaw_rad == pytest.approx(a.jaw_rad, abs=1e-9)
