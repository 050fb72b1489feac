"""Eqs. (20)–(21) produce eq. (22) exactly on the controller's own model, at random states."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from app.control import CartesianImpedance, ImpedanceGains, MasterSlaveMapping, NullSpaceGains
from app.models import build_mtm_model, load_mtm


@pytest.fixture(scope="module")
def law() -> CartesianImpedance:
    gains = ImpedanceGains(mass=[1.5, 1.0, 2.0, 0.5, 1.5, 1.2], stiffness=[100, 80, 120, 50, 100, 90], damping=20.0)
    return CartesianImpedance(build_mtm_model(load_mtm()), gains=gains)


def _random_state(law: CartesianImpedance, rng: np.random.Generator) -> tuple:
    m = law.model
    q = rng.uniform(0.3 * m.lowerPositionLimit, 0.3 * m.upperPositionLimit)
    qd = rng.normal(scale=0.3, size=7)
    T = law.kinematics.tip_pose(q)
    T[:3, :3] = pin.exp3(rng.normal(scale=0.3, size=3)) @ T[:3, :3]
    T[:3, 3] += rng.normal(scale=0.02, size=3)
    return q, qd, T, rng.normal(size=6)


def test_closed_loop_task_dynamics_are_eq22(law: CartesianImpedance) -> None:
    rng = np.random.default_rng(11)
    model, data = law.model, law.model.createData()
    g = law.gains
    for _ in range(25):
        q, qd, T, w_h = _random_state(law, rng)
        step = law.joint_efforts(q, qd, T, wrench_hand_world=w_h)
        J = step.tip.J_tip
        qdd = pin.aba(model, data, q, qd, step.efforts_mtm_Nm + J.T @ w_h - model.damping * qd)  # eq. (19)
        a = step.analytic
        e_ddot = a.J_A @ qdd + a.JAdot_qdot
        residual = g.mass * e_ddot + g.damping * a.error_dot + g.stiffness * a.error - a.wrench_to_analytic(w_h)
        np.testing.assert_allclose(residual, 0.0, atol=1e-8)


def test_null_space_gains_do_not_touch_the_task(law: CartesianImpedance) -> None:
    rng = np.random.default_rng(12)
    q, qd, T, _ = _random_state(law, rng)
    stiff = CartesianImpedance(law.model, gains=law.gains, null_space=NullSpaceGains(50.0, 30.0), q_rest_mtm=q * 0.5)
    a, b = law.joint_efforts(q, qd, T), stiff.joint_efforts(q, qd, T)
    assert not np.allclose(a.efforts_mtm_Nm, b.efforts_mtm_Nm)
    data = law.model.createData()
    qdd_a = pin.aba(law.model, data, q, qd, a.efforts_mtm_Nm - law.model.damping * qd)
    qdd_b = pin.aba(law.model, data, q, qd, b.efforts_mtm_Nm - law.model.damping * qd)
    np.testing.assert_allclose(a.analytic.J_A @ qdd_a, b.analytic.J_A @ qdd_b, atol=1e-9)


def test_wrench_mode_is_the_spring_damper_alone(law: CartesianImpedance) -> None:
    rng = np.random.default_rng(13)
    q, qd, T, _ = _random_state(law, rng)
    step = law.guidance_wrench(q, qd, T)
    a = step.analytic
    w_A = -(law.gains.stiffness * a.error + law.gains.damping * a.error_dot)
    np.testing.assert_allclose(a.wrench_to_analytic(step.wrench_guidance_world), w_A, atol=1e-12)
    assert step.efforts_mtm_Nm is None


def test_master_slave_mapping_round_trip_and_scale() -> None:
    rng = np.random.default_rng(14)
    mapping = MasterSlaveMapping(
        R_mtmbase_psmbase=pin.exp3(rng.normal(size=3)),
        p_offset_mtm_m=np.array([0.0, -0.3, 0.05]),
        R_align_psmtip_mtmtip=pin.exp3(rng.normal(size=3)),
    )
    T_psm = np.eye(4)
    T_psm[:3, :3] = pin.exp3(rng.normal(size=3))
    T_psm[:3, 3] = [0.01, -0.02, -0.1]
    np.testing.assert_allclose(mapping.psm_from_mtm(mapping.mtm_from_psm(T_psm)), T_psm, atol=1e-14)
    T_moved = T_psm.copy()
    T_moved[:3, 3] += [0.001, 0.0, 0.0]
    shift = mapping.mtm_from_psm(T_moved)[:3, 3] - mapping.mtm_from_psm(T_psm)[:3, 3]
    assert np.linalg.norm(shift) == pytest.approx(0.005, rel=1e-12)  # 1 mm at the PSM is 5 mm at scale 0.2


def test_reusing_the_evaluated_kinematics_gives_the_same_efforts() -> None:

    law = CartesianImpedance(build_mtm_model(load_mtm()))
    q = np.array([0.1, 0.3, 0.2, 0.4, -0.2, 0.1, 0.3])
    qd = np.full(7, 0.05)
    T = law.kinematics.tip_pose(q).copy()
    T[:3, 3] += [0.01, -0.02, 0.005]
    step = law.guidance_wrench(q, qd, T)
    fresh = law.joint_efforts(q, qd, T, wrench_guidance_world=step.wrench_guidance_world)
    reused = law.joint_efforts(q, qd, T, wrench_guidance_world=step.wrench_guidance_world, evaluated=step)
    np.testing.assert_array_equal(reused.efforts_mtm_Nm, fresh.efforts_mtm_Nm)
