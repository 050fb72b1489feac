"""MTM kinematics: FK against an independent standard-DH product, Jacobians against finite differences."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from app.kinematics.mtm import (
    MtmKinematics,
    pose_error,
    rotvec_jacobian_inverse,
    rotvec_jacobian_inverse_dot,
)
from app.models import build_mtm_model, load_mtm

FD_STEP = 1e-6
# Central differences with h = 1e-6: truncation ~h² |f'''| and round-off ~1e-16/h; 1e-7 bounds both here.
FD_TOL = 1e-7


@pytest.fixture(scope="module")
def mtm_kin() -> MtmKinematics:
    return MtmKinematics(build_mtm_model(load_mtm()))


def _standard_dh(q: np.ndarray) -> np.ndarray:
    """frame_i = frame_{i-1} RotZ(theta) TransZ(d) TransX(a) RotX(alpha), written out as one matrix."""
    T = np.eye(4)
    for joint, qi in zip(load_mtm().joints, q, strict=True):
        th = qi + np.radians(joint.theta_offset_deg)
        al = np.radians(joint.alpha_deg)
        ct, st, ca, sa = np.cos(th), np.sin(th), np.cos(al), np.sin(al)
        A = np.array(
            [
                [ct, -st * ca, st * sa, joint.a_m * ct],
                [st, ct * ca, -ct * sa, joint.a_m * st],
                [0.0, sa, ca, joint.d_m],
                [0.0, 0.0, 0.0, 1.0],
            ]
        )
        T = T @ A
    return T


def _random_q(mtm_kin: MtmKinematics, rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(mtm_kin.model.lowerPositionLimit, mtm_kin.model.upperPositionLimit)


def test_fk_matches_standard_dh_product(mtm_kin: MtmKinematics) -> None:
    rng = np.random.default_rng(1)
    for _ in range(200):
        q = _random_q(mtm_kin, rng)
        np.testing.assert_allclose(mtm_kin.tip_pose(q), _standard_dh(q), atol=1e-12, rtol=0.0)


def test_geometric_jacobian_matches_finite_differences(mtm_kin: MtmKinematics) -> None:
    rng = np.random.default_rng(2)
    for _ in range(20):
        q = _random_q(mtm_kin, rng)
        T0 = mtm_kin.tip_pose(q)
        J_fd = np.empty((6, 7))
        for i in range(7):
            dq = np.zeros(7)
            dq[i] = FD_STEP
            Tp, Tm = mtm_kin.tip_pose(q + dq), mtm_kin.tip_pose(q - dq)
            J_fd[:3, i] = (Tp[:3, 3] - Tm[:3, 3]) / (2 * FD_STEP)
            # world-frame angular velocity: log(R(q+) R(q-)^T) / 2h
            J_fd[3:, i] = pin.log3(Tp[:3, :3] @ Tm[:3, :3].T) / (2 * FD_STEP)
        np.testing.assert_allclose(mtm_kin.jacobian(q), J_fd, atol=FD_TOL, rtol=0.0)
        np.testing.assert_allclose(T0, mtm_kin.tip_pose(q))


@pytest.mark.parametrize("target_angle_rad", [0.0, 0.03, 0.6, 2.5])  # series branch, closed form, near pi
def test_analytic_jacobian_and_its_derivative_match_finite_differences(
    mtm_kin: MtmKinematics, target_angle_rad: float
) -> None:
    rng = np.random.default_rng(3)
    for _ in range(10):
        q = _random_q(mtm_kin, rng) * 0.8
        qd = rng.normal(size=7)
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        T_target = mtm_kin.tip_pose(q)
        T_target[:3, :3] = pin.exp3(-target_angle_rad * axis) @ T_target[:3, :3]
        T_target[:3, 3] += rng.normal(scale=0.01, size=3)

        def analytic(qq: np.ndarray, T: np.ndarray = T_target, v: np.ndarray = qd):
            return mtm_kin.analytic_state(mtm_kin.tip_state(qq, v), T)

        a0 = analytic(q)
        np.testing.assert_allclose(a0.error, pose_error(mtm_kin.tip_pose(q), T_target))
        J_fd = np.column_stack(
            [(analytic(q + FD_STEP * e).error - analytic(q - FD_STEP * e).error) / (2 * FD_STEP) for e in np.eye(7)]
        )
        np.testing.assert_allclose(a0.J_A, J_fd, atol=FD_TOL * 10, rtol=0.0)
        # d/dt (J_A qd) along q(t) = q + t qd with qd fixed is dJ_A/dt qd.
        Jdot_fd = (analytic(q + FD_STEP * qd).J_A - analytic(q - FD_STEP * qd).J_A) @ qd / (2 * FD_STEP)
        np.testing.assert_allclose(a0.JAdot_qdot, Jdot_fd, atol=1e-6, rtol=0.0)


def test_dJ_qdot_agrees_with_pinocchio_time_variation(mtm_kin: MtmKinematics) -> None:
    rng = np.random.default_rng(4)
    q, qd = _random_q(mtm_kin, rng), rng.normal(size=7)
    tip = mtm_kin.tip_state(q, qd)
    model, data = mtm_kin.model, mtm_kin.model.createData()
    pin.computeJointJacobiansTimeVariation(model, data, q, qd)
    dJ = pin.getFrameJacobianTimeVariation(model, data, mtm_kin.frame_id, pin.LOCAL_WORLD_ALIGNED)
    # The time variation of the LWA Jacobian gives the spatial-like term; they share the angular part
    # and the linear parts differ by omega x v (classical vs spatial acceleration).
    np.testing.assert_allclose(tip.Jdot_qdot_tip[3:], (dJ @ qd)[3:], atol=1e-10)


def test_pose_and_twist_alone_agree_with_the_full_tip_state(mtm_kin: MtmKinematics, rng: np.random.Generator) -> None:
    """The simulator's cheaper per-period call gives the same pose and J qdot as the full state."""
    for _ in range(20):
        q, qd = _random_q(mtm_kin, rng), rng.uniform(-2.0, 2.0, 7)
        full = mtm_kin.tip_state(q, qd)
        T, twist = mtm_kin.tip_pose_twist(q, qd)
        np.testing.assert_allclose(T, full.T_base_tip, rtol=0, atol=1e-14)
        np.testing.assert_allclose(twist, full.twist_tip, rtol=0, atol=1e-12)
        assert np.linalg.norm(twist) > 0.0  # a moving arm: the comparison is not of two zeros


def test_rotvec_jacobian_inverse_maps_angular_velocity_to_phi_dot() -> None:
    rng = np.random.default_rng(5)
    for angle in (1e-4, 0.05, 0.5, 2.0):
        axis = rng.normal(size=3)
        phi = angle * axis / np.linalg.norm(axis)
        omega = rng.normal(size=3)
        R_d = pin.exp3(rng.normal(size=3))
        R = pin.exp3(phi) @ R_d

        def phi_at(t: float, R0: np.ndarray = R, w: np.ndarray = omega, Rd: np.ndarray = R_d) -> np.ndarray:
            return pin.log3(pin.exp3(w * t) @ R0 @ Rd.T)

        phi_dot_fd = (phi_at(FD_STEP) - phi_at(-FD_STEP)) / (2 * FD_STEP)
        np.testing.assert_allclose(rotvec_jacobian_inverse(phi) @ omega, phi_dot_fd, atol=FD_TOL)
        phi_dot = rng.normal(size=3)
        d_fd = (rotvec_jacobian_inverse(phi + FD_STEP * phi_dot) - rotvec_jacobian_inverse(phi - FD_STEP * phi_dot)) / (
            2 * FD_STEP
        )
        np.testing.assert_allclose(rotvec_jacobian_inverse_dot(phi, phi_dot), d_fd, atol=FD_TOL)


def test_wrench_map_preserves_power(mtm_kin: MtmKinematics) -> None:
    rng = np.random.default_rng(6)
    q, qd = _random_q(mtm_kin, rng), rng.normal(size=7)
    T_target = mtm_kin.tip_pose(q)
    T_target[:3, :3] = pin.exp3(np.array([0.3, -0.2, 0.4])) @ T_target[:3, :3]
    tip = mtm_kin.tip_state(q, qd)
    a = mtm_kin.analytic_state(tip, T_target)
    w_h = rng.normal(size=6)
    w_A = a.wrench_to_analytic(w_h)
    assert w_A @ a.error_dot == pytest.approx(w_h @ tip.twist_tip, rel=1e-12)
    np.testing.assert_allclose(a.wrench_from_analytic(w_A), w_h, atol=1e-14)
    assert not np.allclose(w_A, w_h)  # the map is not the identity away from the target
