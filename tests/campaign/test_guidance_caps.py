"""Found by the campaign (fault 5): with the passivity tank on, the commanded wrench stays within the caps.

The tank's local damper is added after the safety filter; before the fix a capped 3 N cue with the hand
moving against it came out at 4.7 N. Property: for any cue within the caps, any tip twist and any tank
energy, the wrench is within the caps and the tank's energy stays >= 0.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from app.control import CartesianImpedance, EnergyTank, GuidanceController
from app.control.step_response import NOMINAL_Q_MTM_DEG
from app.models import build_mtm_model, load_mtm
from app.sim.episode import EPISODE_GAINS, EPISODE_SAFETY

LAW = CartesianImpedance(
    build_mtm_model(load_mtm()), gains=EPISODE_GAINS, q_rest_mtm=np.radians(np.array(NOMINAL_Q_MTM_DEG))
)
CAP_N, CAP_NM = EPISODE_SAFETY.force_cap_N, EPISODE_SAFETY.torque_cap_Nm
DT = 1e-3
unit = st.lists(st.floats(-1, 1), min_size=3, max_size=3).filter(lambda v: np.linalg.norm(v) > 1e-3)


def test_the_damper_of_a_nearly_empty_tank_cannot_push_a_capped_cue_over_the_cap() -> None:
    controller = GuidanceController(LAW, limits=EPISODE_SAFETY, tank=EnergyTank(), dt_s=DT)
    assert controller.tank is not None
    controller.tank.energy_J = 1e-4
    out = controller._tank_within_caps(np.array([CAP_N, 0, 0, 0, 0, 0]), np.array([-0.2, 0, 0, 0, 0, 0]))
    assert np.linalg.norm(out[:3]) <= CAP_N + 1e-12
    assert out[0] > 0  # still the pull, limited
    assert controller.tank.energy_J >= 0.0


@settings(max_examples=300, deadline=None)
@given(
    f_dir=unit, t_dir=unit, f=st.floats(0, CAP_N), t=st.floats(0, CAP_NM), v_dir=unit, w_dir=unit,
    speed=st.floats(0, 1.0), spin=st.floats(0, 10.0), energy=st.floats(0, 0.02),
)  # fmt: skip
def test_any_cue_twist_and_tank_energy_stays_within_the_caps(
    f_dir: list[float], t_dir: list[float], f: float, t: float, v_dir: list[float], w_dir: list[float],
    speed: float, spin: float, energy: float,
) -> None:  # fmt: skip
    controller = GuidanceController(LAW, limits=EPISODE_SAFETY, tank=EnergyTank(), dt_s=DT)
    assert controller.tank is not None
    controller.tank.energy_J = energy
    wrench = np.concatenate((f * np.array(f_dir) / np.linalg.norm(f_dir), t * np.array(t_dir) / np.linalg.norm(t_dir)))
    twist = np.concatenate(
        (speed * np.array(v_dir) / np.linalg.norm(v_dir), spin * np.array(w_dir) / np.linalg.norm(w_dir))
    )
    out = controller._tank_within_caps(wrench, twist)
    assert np.linalg.norm(out[:3]) <= CAP_N * (1 + 1e-12)
    assert np.linalg.norm(out[3:]) <= CAP_NM * (1 + 1e-12)
    assert controller.tank.energy_J >= 0.0
