"""Energy tank: never negative; keeps a 50 ms delayed guidance loop from sustaining an oscillation."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.control import (
    CartesianImpedance,
    EnergyTank,
    GuidanceController,
    GuidanceMode,
    ImpedanceGains,
    SafetyLimits,
    TankConfig,
)
from app.control.step_response import NOMINAL_Q_MTM_DEG, _displaced_start
from app.models import build_mtm_model, load_mtm
from app.sim.mtm_plant import MtmPlant

DT = 1e-3
vec6 = st.lists(st.floats(min_value=-1e3, max_value=1e3, allow_nan=False), min_size=6, max_size=6)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(vec6, vec6), min_size=1, max_size=100))
def test_tank_energy_never_negative_nor_above_max(steps: list) -> None:
    tank = EnergyTank()
    for w, v in steps:
        tank.apply(np.array(w), np.array(v), DT)
        assert 0.0 <= tank.energy_J <= tank.config.max_J


def test_empty_tank_cannot_inject_energy() -> None:
    tank = EnergyTank(TankConfig(initial_J=0.0))
    twist = np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.0])
    out = tank.apply(np.array([2.0, 0.0, 0.0, 0.0, 0.0, 0.0]), twist, DT)
    assert out @ twist <= 0.0  # only the local damper remains
    assert tank.energy_J == 0.0


# Wrench mode (body/servo_cf) on the simulated arm: the loop acts on the MTM's own light inertia, where
# a 50 ms delay destabilises the damper. Rotational gains are tiny because the wrist inertia is ~1e-5.
GAINS = ImpedanceGains(stiffness=[100, 100, 100, 1e-3, 1e-3, 1e-3], damping=[20, 20, 20, 1e-5, 1e-5, 1e-5])


def _delayed_episode(delay_s: float, *, with_tank: bool, duration_s: float = 3.0) -> tuple[np.ndarray, list[float]]:
    desc = load_mtm()
    q_nominal = np.radians(NOMINAL_Q_MTM_DEG)
    law = CartesianImpedance(build_mtm_model(desc), gains=GAINS, q_rest_mtm=q_nominal)
    T_target = law.kinematics.tip_pose(q_nominal)
    q0 = _displaced_start(law.kinematics, q_nominal, T_target, np.array([0.01, 0, 0, 0, 0, 0]))
    plant = MtmPlant(desc, q0_mtm=q0)
    guidance = GuidanceController(law, mode=GuidanceMode.CARTESIAN_WRENCH, limits=SafetyLimits(max_input_age_s=0.1))
    tank = EnergyTank() if with_tank else None
    link: deque = deque()
    delay_steps = round(delay_s / DT)
    error_m, energy_J = [], []
    for _ in range(round(duration_s / DT)):
        link.append((plant.t_s, plant.q_mtm.copy(), plant.qd_mtm.copy()))
        stamp, q, qd = link.popleft() if len(link) > delay_steps else link[0]
        cmd = guidance.update(
            q_mtm=q, qd_mtm=qd, state_stamp_s=stamp, T_base_target=T_target, target_stamp_s=stamp, now_s=plant.t_s
        )
        wrench = cmd.wrench_tip_world
        if tank is not None:  # the tank runs next to the arm, on the current twist
            wrench = tank.apply(wrench, plant.tip_twist(), DT)
            energy_J.append(tank.energy_J)
        plant.command_wrench(wrench)
        plant.step()
        error_m.append(np.linalg.norm(law.kinematics.tip_pose(plant.q_mtm)[:3, 3] - T_target[:3, 3]))
    return np.array(error_m), energy_J


def _peaks(error_m: np.ndarray, windows: int = 6) -> np.ndarray:
    return np.array([w.max() for w in np.array_split(error_m, windows)])


@pytest.mark.parametrize("delay_s", [0.01, 0.05])
def test_delayed_guidance_with_tank_stays_stable(delay_s: float) -> None:
    error_m, energy_J = _delayed_episode(delay_s, with_tank=True)
    peaks = _peaks(error_m)
    assert min(energy_J) >= 0.0
    assert np.all(np.diff(peaks) <= 1e-4)  # oscillation never grows from one 0.5 s window to the next
    assert peaks[-1] < 0.001  # and has died out: within 1 mm of the target


def test_without_tank_the_50ms_loop_keeps_oscillating() -> None:
    """Control for the test above: the same loop without the tank does not settle."""
    peaks = _peaks(_delayed_episode(0.05, with_tank=False)[0])
    assert peaks[-1] > 0.005
