"""Teleoperation: incremental scale, clutch holds, no following before alignment, jaw map."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from app.control.errors import InvalidTeleoperationInput
from app.control.master_slave import MasterSlaveMapping
from app.control.teleoperation import (
    JawMap,
    Teleoperation,
    TeleoperationCommand,
    TeleoperationState,
    rotation_angle,
)
from app.kinematics.se3 import make_transform


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    return pin.exp3(rng.normal(size=3))


def _setup(rng: np.random.Generator) -> tuple[Teleoperation, np.ndarray, np.ndarray]:
    """A mapping with a random coupling and alignment, an MTM pose aligned with a PSM pose."""
    mapping = MasterSlaveMapping(_random_rotation(rng), np.zeros(3), _random_rotation(rng), 0.2)
    T_psm = make_transform(_random_rotation(rng), rng.uniform(-0.05, 0.05, 3) + np.array([0.0, 0.0, -0.12]))
    R_mtm = mapping.R_mtmbase_psmbase @ T_psm[:3, :3] @ mapping.R_align_psmtip_mtmtip
    T_mtm = make_transform(R_mtm, rng.uniform(-0.2, 0.2, 3))
    return Teleoperation(mapping), T_mtm, T_psm


def _update(
    tele: Teleoperation, T_mtm: np.ndarray, T_psm: np.ndarray, *, clutch: bool = False, gripper: float = 0.5
) -> TeleoperationCommand:
    return tele.update(
        T_mtmbase_mtmtip=T_mtm, gripper_rad=gripper, clutch_pressed=clutch, T_psmbase_psmtip_measured=T_psm
    )


def test_psm_moves_by_scale_times_mtm_translation_and_follows_orientation(rng: np.random.Generator) -> None:
    for _ in range(20):
        tele, T_mtm, T_psm = _setup(rng)
        first = _update(tele, T_mtm, T_psm)
        assert first.state is TeleoperationState.FOLLOWING
        assert first.servo_cp is not None
        np.testing.assert_allclose(first.servo_cp, T_psm, atol=1e-12)  # engaging does not jump the tool
        d_mtm = rng.uniform(-0.05, 0.05, 3)
        R_turn = pin.exp3(rng.normal(scale=0.3, size=3))
        T_moved = make_transform(R_turn @ T_mtm[:3, :3], T_mtm[:3, 3] + d_mtm)
        cmd = _update(tele, T_moved, T_psm)
        assert cmd.servo_cp is not None
        R_c = tele.mapping_base.R_mtmbase_psmbase
        np.testing.assert_allclose(cmd.servo_cp[:3, 3] - T_psm[:3, 3], 0.2 * R_c.T @ d_mtm, atol=1e-12)
        np.testing.assert_allclose(cmd.servo_cp[:3, :3], R_c.T @ R_turn @ R_c @ T_psm[:3, :3], atol=1e-12)
        # The latched mapping (eq. 18) maps the commanded tool pose back to the MTM pose.
        mapping = tele.mapping()
        assert mapping is not None
        np.testing.assert_allclose(mapping.mtm_from_psm(cmd.servo_cp), T_moved, atol=1e-12)


def test_clutch_holds_the_psm_and_rereferences_on_release(rng: np.random.Generator) -> None:
    tele, T_mtm, T_psm = _setup(rng)
    _update(tele, T_mtm, T_psm)
    T_a = T_mtm.copy()
    T_a[:3, 3] += [0.02, 0.0, 0.0]
    before = _update(tele, T_a, T_psm).servo_cp
    assert before is not None
    T_b = T_a.copy()
    T_b[:3, 3] += [0.0, 0.1, -0.03]  # the hand repositions while clutched
    held = _update(tele, T_b, T_psm, clutch=True)
    assert held.state is TeleoperationState.CLUTCHED and held.jaw_rad is None
    assert held.servo_cp is not None
    np.testing.assert_allclose(held.servo_cp, before, atol=1e-12)
    released = _update(tele, T_b, before)  # the PSM sits at the held pose
    assert released.state is TeleoperationState.FOLLOWING
    assert released.servo_cp is not None
    np.testing.assert_allclose(released.servo_cp, before, atol=1e-12)  # no jump from the clutched travel
    T_c = T_b.copy()
    T_c[:3, 3] += [0.0, 0.0, 0.01]
    after = _update(tele, T_c, before).servo_cp
    assert after is not None
    np.testing.assert_allclose(after[:3, 3] - before[:3, 3], 0.2 * tele.mapping_base.R_mtmbase_psmbase.T @ [0, 0, 0.01])


def test_no_following_until_aligned_and_misalignment_reported(rng: np.random.Generator) -> None:
    tele, T_mtm, T_psm = _setup(rng)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    for angle_deg, follows in ((25.0, False), (12.0, False), (9.0, True)):
        T_off = T_mtm.copy()
        T_off[:3, :3] = pin.exp3(math.radians(angle_deg) * axis) @ T_mtm[:3, :3]
        T_off[:3, 3] += [0.03, 0.0, 0.0]
        cmd = _update(tele, T_off, T_psm)
        assert cmd.misalignment_rad == pytest.approx(math.radians(angle_deg), abs=1e-9)
        if not follows:
            assert cmd.state is TeleoperationState.ALIGNING and cmd.jaw_rad is None
            assert cmd.servo_cp is not None
            np.testing.assert_allclose(cmd.servo_cp, T_psm, atol=1e-12)  # the PSM holds where it is
            assert tele.mapping() is None
        else:
            assert cmd.state is TeleoperationState.FOLLOWING and cmd.jaw_rad is not None


def test_jaw_is_a_clipped_linear_map_of_the_gripper() -> None:
    jaw = JawMap()
    assert jaw.jaw_from_gripper(jaw.gripper_closed_rad) == pytest.approx(jaw.jaw_closed_rad)
    assert jaw.jaw_from_gripper(jaw.gripper_open_rad) == pytest.approx(jaw.jaw_open_rad)
    mid = 0.5 * (jaw.gripper_closed_rad + jaw.gripper_open_rad)
    assert jaw.jaw_from_gripper(mid) == pytest.approx(0.5 * (jaw.jaw_closed_rad + jaw.jaw_open_rad))
    assert jaw.jaw_from_gripper(math.radians(200.0)) == pytest.approx(jaw.jaw_upper_rad)
    assert jaw.jaw_from_gripper(math.radians(-200.0)) == pytest.approx(jaw.jaw_lower_rad)
    with pytest.raises(InvalidTeleoperationInput, match="finite"):
        jaw.jaw_from_gripper(math.nan)
    with pytest.raises(InvalidTeleoperationInput, match="must exceed"):
        JawMap(gripper_closed_rad=1.0, gripper_open_rad=0.5)


def test_bad_poses_raise_typed_errors(rng: np.random.Generator) -> None:
    tele, _, T_psm = _setup(rng)
    with pytest.raises(InvalidTeleoperationInput, match="4x4"):
        _update(tele, np.full((4, 4), np.nan), T_psm)
    with pytest.raises(InvalidTeleoperationInput, match="alignment_tolerance_rad"):
        Teleoperation(alignment_tolerance_rad=0.0)
    assert rotation_angle(np.eye(3)) == 0.0
