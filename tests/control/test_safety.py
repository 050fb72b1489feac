"""Caps, rate limits, NaN/stale rejection and gain validation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.control import (
    CartesianImpedance,
    GuidanceController,
    GuidanceMode,
    ImpedanceGains,
    InvalidGain,
    InvalidLimit,
    SafetyLimits,
    WrenchSafetyFilter,
    WrenchStatus,
    discrete_loop_spectral_radius,
    validate_gains,
)
from app.control.step_response import NOMINAL_Q_MTM_DEG
from app.models import build_mtm_model, load_mtm

DT = 1e-3
LIMITS = SafetyLimits()
big = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)
wrenches = st.lists(st.lists(big, min_size=6, max_size=6), min_size=1, max_size=60)


@settings(max_examples=200, deadline=None)
@given(wrenches)
def test_output_never_exceeds_caps_or_rates(sequence: list[list[float]]) -> None:
    f = WrenchSafetyFilter(LIMITS)
    previous = np.zeros(6)
    for k, w in enumerate(sequence):
        out = f.apply(np.array(w), input_stamp_s=k * DT, now_s=k * DT).wrench_world
        assert np.linalg.norm(out[:3]) <= LIMITS.force_cap_N * (1 + 1e-12)
        assert np.linalg.norm(out[3:]) <= LIMITS.torque_cap_Nm * (1 + 1e-12)
        assert np.linalg.norm(out[:3] - previous[:3]) <= LIMITS.force_rate_N_per_s * DT * (1 + 1e-9)
        assert np.linalg.norm(out[3:] - previous[3:]) <= LIMITS.torque_rate_Nm_per_s * DT * (1 + 1e-9)
        previous = out


@settings(max_examples=200, deadline=None)
@given(wrenches, st.integers(min_value=0, max_value=5), st.sampled_from([math.nan, math.inf, -math.inf]))
def test_nan_input_gives_exactly_zero(sequence: list[list[float]], index: int, bad: float) -> None:
    f = WrenchSafetyFilter(LIMITS)
    for k, w in enumerate(sequence):
        f.apply(np.array(w), input_stamp_s=k * DT, now_s=k * DT)
    w = np.array(sequence[-1])
    w[index] = bad
    result = f.apply(w, input_stamp_s=len(sequence) * DT, now_s=len(sequence) * DT)
    assert result.status is WrenchStatus.NAN_INPUT
    assert np.array_equal(result.wrench_world, np.zeros(6))


@settings(max_examples=200, deadline=None)
@given(st.lists(big, min_size=6, max_size=6), st.floats(min_value=LIMITS.max_input_age_s * 1.0001, max_value=1e6))
def test_stale_input_gives_exactly_zero(w: list[float], age_s: float) -> None:
    f = WrenchSafetyFilter(LIMITS)
    f.apply(np.array(w), input_stamp_s=0.0, now_s=0.0)
    result = f.apply(np.array(w), input_stamp_s=1.0, now_s=1.0 + age_s)
    assert result.status is WrenchStatus.STALE_INPUT
    assert np.array_equal(result.wrench_world, np.zeros(6))


def test_fresh_input_passes_unchanged_when_within_limits() -> None:
    f = WrenchSafetyFilter(LIMITS)
    w = np.array([0.05, 0.0, 0.0, 0.0, 0.001, 0.0])
    result = f.apply(w, input_stamp_s=0.0, now_s=0.01)
    np.testing.assert_array_equal(result.wrench_world, w)
    assert result.status is WrenchStatus.OK


@pytest.fixture(scope="module")
def law() -> CartesianImpedance:
    return CartesianImpedance(build_mtm_model(load_mtm()), gains=ImpedanceGains(stiffness=[100, 100, 100, 50, 50, 50]))


@pytest.fixture
def controller(law: CartesianImpedance) -> GuidanceController:
    return GuidanceController(law, mode=GuidanceMode.JOINT_EFFORTS)  # fresh filter state per test


@pytest.mark.parametrize("what", ["q", "qd", "target", "stale_state", "stale_target"])
def test_guidance_outputs_zero_wrench_from_nan_or_stale_input(controller: GuidanceController, what: str) -> None:
    q = np.radians(NOMINAL_Q_MTM_DEG)
    qd = np.full(7, 0.1)
    T = controller.law.kinematics.tip_pose(q)
    T[:3, 3] += 0.01  # 1 N of guidance if the input were good
    now, state_stamp, target_stamp = 1.0, 1.0, 1.0
    good = controller.update(q_mtm=q, qd_mtm=qd, state_stamp_s=1.0, T_base_target=T, target_stamp_s=1.0, now_s=1.0)
    assert np.linalg.norm(good.wrench_tip_world) > 0.0  # control: the same call with good input does push
    if what == "q":
        q = q.copy()
        q[3] = np.nan
    elif what == "qd":
        qd = qd.copy()
        qd[0] = np.inf
    elif what == "target":
        T = T.copy()
        T[0, 3] = np.nan
    elif what == "stale_state":
        state_stamp = now - 0.2
    else:
        target_stamp = now - 0.2
    cmd = controller.update(
        q_mtm=q, qd_mtm=qd, state_stamp_s=state_stamp, T_base_target=T, target_stamp_s=target_stamp, now_s=now
    )
    assert np.array_equal(cmd.wrench_tip_world, np.zeros(6))
    assert np.array_equal(cmd.wrench_tip_body, np.zeros(6))
    if what in ("q", "qd", "stale_state"):
        assert cmd.efforts_mtm_Nm is None  # nothing safe to send; the arm's watchdog holds it
    else:
        assert cmd.efforts_mtm_Nm is not None and np.all(np.isfinite(cmd.efforts_mtm_Nm))


def test_table_i_gains_pass_validation() -> None:
    assert validate_gains(ImpedanceGains()) is not None
    assert discrete_loop_spectral_radius(mass=1.5, stiffness=100.0, damping=20.0, dt_s=DT) < 1.0


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"stiffness": -1.0}, "greater than 0"),
        ({"damping": math.nan}, "must be finite"),
        ({"mass": math.inf}, "must be finite"),
        ({"stiffness": 1e5}, "at most 10000"),
        ({"mass": [1.0, 2.0]}, "6 values"),
    ],
)
def test_malformed_gains_raise_invalid_gain(kwargs: dict, message: str) -> None:
    with pytest.raises(InvalidGain, match=message):
        ImpedanceGains(**kwargs)


def test_gains_unstable_at_1khz_are_refused() -> None:
    # In wrench mode the loop acts on the wrist's own inertia (about 1e-5 kg·m²), not on M_m.
    apparent = np.array([0.6, 0.6, 0.6, 1e-5, 1e-5, 1e-5])
    with pytest.raises(InvalidGain, match="unstable at 1000 Hz"):
        validate_gains(ImpedanceGains(), apparent_mass=apparent)
    gentle = ImpedanceGains(stiffness=[100, 100, 100, 1e-3, 1e-3, 1e-3], damping=[20, 20, 20, 1e-5, 1e-5, 1e-5])
    validate_gains(gentle, apparent_mass=apparent)


def test_gains_exceeding_the_cap_at_the_working_error_are_refused() -> None:
    with pytest.raises(InvalidGain, match=r"above the cap 3 N; allowed K_p <= 100"):
        validate_gains(ImpedanceGains(stiffness=[150, 100, 100, 100, 100, 100]))
    with pytest.raises(InvalidGain, match="axis rx"):
        validate_gains(ImpedanceGains(), SafetyLimits(max_error_rad=0.01))


@pytest.mark.parametrize("field", ["force_cap_N", "torque_cap_Nm", "max_input_age_s"])
@pytest.mark.parametrize("value", [0.0, -1.0, math.nan, math.inf])
def test_bad_limits_raise_invalid_limit(field: str, value: float) -> None:
    with pytest.raises(InvalidLimit, match=field):
        SafetyLimits(**{field: value})
