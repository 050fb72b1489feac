"""The simulated MTM: dynamics signs, energy, joint-limit stops, hold mode and model error."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from app.control.step_response import NOMINAL_Q_MTM_DEG
from app.errors import NeedleGuideError
from app.models import load_mtm
from app.sim.mtm_plant import HOLD_TIMEOUT_S, MtmPlant

Q0 = np.radians(NOMINAL_Q_MTM_DEG)


def _gravity(plant: MtmPlant) -> np.ndarray:
    return pin.computeGeneralizedGravity(plant.model, plant.data, plant.q_mtm).copy()


def _energy(plant: MtmPlant) -> float:
    pin.computeAllTerms(plant.model, plant.data, plant.q_mtm, plant.qd_mtm)
    return float(pin.computeKineticEnergy(plant.model, plant.data, plant.q_mtm, plant.qd_mtm)) + float(
        pin.computePotentialEnergy(plant.model, plant.data, plant.q_mtm)
    )


def test_gravity_compensation_holds_the_arm_still() -> None:
    plant = MtmPlant(load_mtm(), q0_mtm=Q0)
    for _ in range(200):
        plant.command_efforts(_gravity(plant))
        plant.step()
    np.testing.assert_allclose(plant.q_mtm, Q0, atol=1e-10)


def test_unpowered_arm_falls_and_loses_energy_to_friction() -> None:
    plant = MtmPlant(load_mtm(), q0_mtm=Q0, hold_timeout_s=10.0)
    energies = [_energy(plant)]
    for _ in range(300):
        plant.step()  # zero efforts: gravity pulls, friction dissipates
        energies.append(_energy(plant))
    assert np.linalg.norm(plant.q_mtm - Q0) > 0.01
    # Mechanical energy never increases (RK4 at 1 kHz adds no energy beyond round-off).
    assert np.max(np.diff(energies)) < 1e-9
    assert not plant.limit_events or all(e.joint_name for e in plant.limit_events)


def test_joint_limit_is_a_hard_stop_that_reports_itself() -> None:
    desc = load_mtm()
    plant = MtmPlant(desc, q0_mtm=Q0)
    upper = np.radians(desc.joints[0].upper_deg)
    reports = []
    for _ in range(600):
        # 1 N·m on outer_yaw towards its upper limit; a computed-torque PD keeps the other joints in place.
        M = pin.crba(plant.model, plant.data, plant.q_mtm)
        M = np.triu(M) + np.triu(M, 1).T
        tau = _gravity(plant) + M @ (400.0 * (Q0 - plant.q_mtm) - 40.0 * plant.qd_mtm)
        tau[0] = _gravity(plant)[0] + 1.0
        plant.command_efforts(tau)
        reports.append(plant.step())
    events = [ev for r in reports for ev in r.limit_events]
    assert [(ev.joint_name, ev.side) for ev in events] == [("outer_yaw", "upper")]  # reported once while pressed
    assert plant.limit_events == events
    assert plant.q_mtm[0] == pytest.approx(upper, abs=1e-12)
    assert plant.qd_mtm[0] == 0.0
    assert plant.at_limit[0] and not plant.at_limit[1:].any()


def test_hold_mode_latches_position_when_commands_stop() -> None:
    plant = MtmPlant(load_mtm(), q0_mtm=Q0)
    plant.command_efforts(_gravity(plant))
    steps_to_hold = None
    for k in range(1000):
        report = plant.step()
        if report.in_hold and steps_to_hold is None:
            steps_to_hold = k + 1
    assert steps_to_hold is not None
    assert steps_to_hold * plant.dt_s == pytest.approx(HOLD_TIMEOUT_S + plant.dt_s, abs=1.5e-3)
    np.testing.assert_allclose(plant.q_mtm, Q0, atol=1e-3)
    plant.command_efforts(np.zeros(7))  # a new command releases the hold
    assert not plant.in_hold


def test_without_hold_the_stale_command_lets_the_arm_fall() -> None:
    """Control for the hold test: the same scenario with the watchdog disabled does move."""
    plant = MtmPlant(load_mtm(), q0_mtm=Q0, hold_timeout_s=10.0)
    plant.command_efforts(np.zeros(7))
    for _ in range(300):
        plant.step()
    assert np.linalg.norm(plant.q_mtm - Q0) > 0.01


def test_model_error_scales_masses_and_friction() -> None:
    desc = load_mtm()
    nominal, heavy = MtmPlant(desc, q0_mtm=Q0), MtmPlant(desc, q0_mtm=Q0, model_error=0.2)
    for a, b in zip(nominal.model.inertias[1:], heavy.model.inertias[1:], strict=True):
        assert b.mass == pytest.approx(1.2 * a.mass)
    np.testing.assert_allclose(heavy.model.damping, 1.2 * nominal.model.damping)


def test_bad_input_raises_typed_errors() -> None:
    plant = MtmPlant(load_mtm(), q0_mtm=Q0)
    with pytest.raises(NeedleGuideError, match="7 finite"):
        plant.command_efforts(np.full(7, np.nan))
    with pytest.raises(NeedleGuideError, match="inside the joint limits"):
        MtmPlant(load_mtm(), q0_mtm=np.full(7, 10.0))
