"""The hand gizmo's mapping onto the MTM and the needle nudges, as pure functions (no viser, no bus)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.bus.schemas import MAX_NUDGE_TRANSLATION_M
from app.control.master_slave import MasterSlaveMapping
from app.control.teleoperation import Teleoperation, TeleoperationState
from app.dashboard.errors import DashboardError
from app.dashboard.hand import (
    HandCoupling,
    RateLimit,
    browser_pose,
    check_hand_reach,
    check_needle_offset,
    jogged,
    needle_nudge,
    needle_step,
    sim_hand,
    wxyz_from_transform,
)
from app.grasp.stitch import axis_angle_matrix
from app.kinematics.se3 import Array, make_transform, matrix_from_quaternion_xyzw, transform_inverse


def _random_pose(rng: np.random.Generator, spread_m: float = 0.1) -> Array:
    q = rng.normal(size=4)
    return make_transform(matrix_from_quaternion_xyzw(q / np.linalg.norm(q)), rng.uniform(-spread_m, spread_m, 3))


def _angle(A: Array, B: Array) -> float:
    return math.acos(min(1.0, max(-1.0, (float(np.trace(A[:3, :3] @ B[:3, :3].T)) - 1.0) / 2.0)))


def test_browser_pose_round_trips_viser_quaternion_order(rng: np.random.Generator) -> None:
    for _ in range(50):
        T = _random_pose(rng)
        back = browser_pose(T[:3, 3], wxyz_from_transform(T))
        assert np.allclose(back, T, atol=1e-12)


@pytest.mark.parametrize(
    ("position", "wxyz", "reason"),
    [
        ((math.nan, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), "finite"),
        ((0.0, 0.0, 0.0), (1.0, math.inf, 0.0, 0.0), "finite"),
        ((0.0, 0.0), (1.0, 0.0, 0.0, 0.0), "3 position"),
        ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), "4 quaternion"),
        ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0), "unit quaternion"),
        ((0.0, 0.0, 0.0), (2.0, 0.0, 0.0, 0.0), "unit quaternion"),
        (("a", 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), "numbers"),
    ],
)
def test_browser_pose_refuses_malformed_values(position: object, wxyz: object, reason: str) -> None:
    with pytest.raises(DashboardError, match=reason):
        browser_pose(position, wxyz)  # type: ignore[arg-type]


def test_coupling_maps_the_gizmo_to_the_mtm_and_back(rng: np.random.Generator) -> None:
    for _ in range(50):
        T_wb, T_mtm, T_tip = _random_pose(rng), _random_pose(rng), _random_pose(rng)
        coupling = HandCoupling.latch(T_mtm, T_tip, T_wb, scale=0.2)
        assert np.allclose(coupling.mtm_from_gizmo(T_tip), T_mtm, atol=1e-12)  # no jump when taking hold
        G = _random_pose(rng)
        assert np.allclose(coupling.gizmo_from_mtm(coupling.mtm_from_gizmo(G)), G, atol=1e-12)


def test_the_mtm_target_makes_teleoperation_command_the_gizmo_pose(rng: np.random.Generator) -> None:
    """The inverse of what the simulator does: its teleoperation, latched where the hand took hold, sends
    the PSM exactly to the gizmo when the MTM is at the target the dashboard sends."""
    for _ in range(20):
        T_wb, T_mtm0, T_tip0 = _random_pose(rng), _random_pose(rng), _random_pose(rng)
        T_psm0 = transform_inverse(T_wb) @ T_tip0
        R_c = T_mtm0[:3, :3] @ T_psm0[:3, :3].T  # app.sim.dvrk: aligned at the start
        teleop = Teleoperation(MasterSlaveMapping(R_c, np.zeros(3), np.eye(3), 0.3))
        first = teleop.update(
            T_mtmbase_mtmtip=T_mtm0, gripper_rad=0.5, clutch_pressed=False, T_psmbase_psmtip_measured=T_psm0
        )
        assert first.state is TeleoperationState.FOLLOWING
        coupling = HandCoupling.latch(T_mtm0, T_tip0, T_wb, scale=0.3)
        G = T_tip0.copy()
        G[:3, :3] = axis_angle_matrix(np.array([0.0, 0.6, 0.8]), 0.2) @ G[:3, :3]
        G[:3, 3] += rng.uniform(-0.01, 0.01, 3)
        command = teleop.update(
            T_mtmbase_mtmtip=coupling.mtm_from_gizmo(G),
            gripper_rad=0.5,
            clutch_pressed=False,
            T_psmbase_psmtip_measured=T_psm0,
        )
        assert command.servo_cp is not None
        assert np.allclose(T_wb @ command.servo_cp, G, atol=1e-10)


def test_sim_hand_carries_the_pose_and_refuses_what_the_schema_refuses(rng: np.random.Generator) -> None:
    T = _random_pose(rng)
    hand = sim_hand(T, stamp=5.0)
    assert hand.mtm_pose is not None and np.allclose(hand.mtm_pose.position_m, T[:3, 3])
    R = matrix_from_quaternion_xyzw(hand.mtm_pose.quaternion_xyzw)
    assert np.allclose(R, T[:3, :3], atol=1e-12)
    with pytest.raises(DashboardError, match="reach_duration_s"):
        sim_hand(T, reach_duration_s=0.0)
    with pytest.raises(DashboardError, match="gripper_rad"):
        sim_hand(T, gripper_rad=3.0)


def test_needle_step_is_bounded_and_reaches_the_target_in_steps(rng: np.random.Generator) -> None:
    start = _random_pose(rng)
    target = make_transform(
        axis_angle_matrix(np.array([1.0, 0.0, 0.0]), 0.4) @ start[:3, :3], start[:3, 3] + [0.12, -0.02, 0.0]
    )
    T, steps = start, 0
    while _angle(T, target) > 1e-12 or np.linalg.norm(T[:3, 3] - target[:3, 3]) > 1e-12:
        translation, rotation, T = needle_step(T, target)
        assert np.all(np.abs(translation) <= MAX_NUDGE_TRANSLATION_M)
        needle_nudge(translation, rotation)  # the schema accepts every step
        steps += 1
        assert steps < 10
    assert steps == 3  # 12 cm at 5 cm per nudge


def test_nudge_with_nan_is_refused() -> None:
    with pytest.raises(DashboardError, match="needle_nudge"):
        needle_nudge([math.nan, 0.0, 0.0], [0.0, 0.0, 0.0])


def test_workspace_bounds() -> None:
    T = np.eye(4)
    check_hand_reach(T, [0.0, 0.0, 0.29])
    with pytest.raises(DashboardError, match="within 30 cm"):
        check_hand_reach(T, [0.0, 0.0, 0.31])
    moved = make_transform(np.eye(3), [0.0, 0.049, 0.0])
    check_needle_offset(moved, np.eye(4))
    with pytest.raises(DashboardError, match="50 mm"):
        check_needle_offset(make_transform(np.eye(3), [0.0, 0.051, 0.0]), np.eye(4))
    with pytest.raises(DashboardError, match="turned 100 deg"):
        check_needle_offset(
            make_transform(axis_angle_matrix(np.array([0.0, 0.0, 1.0]), math.radians(100)), [0, 0, 0]), np.eye(4)
        )


def test_jog_moves_along_the_pose_own_axis(rng: np.random.Generator) -> None:
    T = _random_pose(rng)
    out = jogged(T, 2, -1.0, step_m=0.002)
    assert np.allclose(out[:3, 3], T[:3, 3] - 0.002 * T[:3, 2]) and np.array_equal(out[:3, :3], T[:3, :3])
    with pytest.raises(DashboardError):
        jogged(T, 3, 1.0)


def test_rate_limit() -> None:
    limit = RateLimit(1.0 / 30.0)
    assert limit.ready(0.0)
    limit.mark(0.0)
    assert not limit.ready(0.02) and limit.ready(1.0 / 30.0)
    with pytest.raises(ValueError):
        RateLimit(0.0)
