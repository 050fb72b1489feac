"""The simulated PSM: servo_cp tracking with CLIK, clipping at the limits, the jaw closing on the needle."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.errors import NeedleGuideError
from app.grasp import GraspProblem
from app.kinematics.se3 import orientation_error
from app.sim.clik import ClikOptions, min_jerk
from app.sim.episode import psm_grasp_pose
from app.sim.psm_sim import NeedleInReach, PsmSim, jaw_contact_angle


def _start(port: GraspProblem) -> np.ndarray:
    _, q = psm_grasp_pose(port, np.array([0.3, 0.0]), port.stitch.T_base_needle_at(0.0))
    return q


def test_tracks_a_smooth_servo_cp_stream_with_the_clik_lag(port: GraspProblem, rng: np.random.Generator) -> None:
    q0 = _start(port)
    sim = PsmSim(port.psm, port.limits, q0_psm=q0)
    T0 = sim.tip_pose()
    q_goal = q0 + rng.uniform(-0.1, 0.1, 6) * [1, 1, 0.1, 1, 1, 1]
    T1 = port.kin.fk(q_goal)
    duration = 1.0
    steps = round(duration / sim.dt_s) + 300
    # Interpolate in joint space then map to poses: a smooth, reachable servo_cp stream.
    s, _ = min_jerk(np.arange(steps) * sim.dt_s, duration)
    stream = port.kin.fk(q0 + s[:, None] * (q_goal - q0))
    errors_m = np.empty(steps)
    for k, T in enumerate(stream):
        sim.servo_cp(T)
        errors_m[k] = sim.step().tracking_error_m
    # No feed-forward twist: sampled CLIK e_{k+1} = (1 - K dt) (e_k + v_d dt) lags by v_d (1 - K dt) / K.
    speed = np.linalg.norm(np.diff(stream[:, :3, 3], axis=0), axis=1) / sim.dt_s
    k_dt = sim.options.gain_per_s * sim.dt_s
    lag = speed.max() * (1.0 - k_dt) / sim.options.gain_per_s
    assert lag > 5e-5  # the stream is fast enough for the bound to mean something
    assert errors_m.max() == pytest.approx(lag, rel=0.05)
    final = sim.tip_pose()
    assert np.linalg.norm(final[:3, 3] - T1[:3, 3]) < 1e-8  # converged once the stream stops
    assert np.linalg.norm(orientation_error(T1[:3, :3], final[:3, :3])) < 1e-7
    assert not sim.saturation_steps.any()
    assert np.linalg.norm(T1[:3, 3] - T0[:3, 3]) > 1e-3  # the test moved the tool


def test_target_beyond_a_limit_is_clipped_and_reported(port: GraspProblem) -> None:
    q0 = _start(port)
    sim = PsmSim(port.psm, port.limits, q0_psm=q0)
    q_beyond = q0.copy()
    q_beyond[0] = port.limits.upper[0] + 0.2  # yaw 0.2 rad past its upper limit
    sim.servo_cp(port.kin.fk(q_beyond))
    states = [sim.step() for _ in range(400)]
    assert sim.q_psm[0] == pytest.approx(port.limits.upper[0], abs=1e-15)
    assert np.all(sim.q_psm >= port.limits.lower) and np.all(sim.q_psm <= port.limits.upper)
    assert states[-1].saturated[0] and sim.saturation_steps[0] > 100
    assert states[-1].tracking_error_m > 1e-3  # the tool cannot reach the target: the paper's saturation


def test_jaw_closes_on_the_needle_only_when_it_lies_between_the_jaws(port: GraspProblem) -> None:
    T_bn = port.stitch.T_base_needle_at(0.0)
    z = np.array([0.3, 0.0])
    T_grasp, q = psm_grasp_pose(port, z, T_bn)
    needle = NeedleInReach(port.manifold, T_bn)
    contact = jaw_contact_angle(needle.wire_diameter_m, needle.contact_distance_m)
    assert contact == pytest.approx(needle.contact_angle_rad) and 0.0 < contact < math.radians(10.0)

    on = PsmSim(port.psm, port.limits, q0_psm=q, jaw0_rad=math.radians(40.0), needle=needle)
    on.servo_jaw(math.radians(-20.0))
    for _ in range(500):
        state = on.step()
    assert state.holding_needle and state.jaw_rad == pytest.approx(contact)

    T_off = T_grasp.copy()
    T_off[:3, 3] += 0.004 * T_grasp[:3, 2]  # 4 mm along the approach axis: the needle is not between the jaws
    q_off = port.kin.ik(T_off).q
    q_off[3] = q[3] + (q_off[3] - q[3] + math.pi) % (2 * math.pi) - math.pi
    off = PsmSim(port.psm, port.limits, q0_psm=q_off, jaw0_rad=math.radians(40.0), needle=needle)
    off.servo_jaw(math.radians(-20.0))
    for _ in range(500):
        state = off.step()
    assert not state.holding_needle and state.jaw_rad == pytest.approx(math.radians(-20.0))

    on.servo_jaw(math.radians(30.0))  # opening lets go
    for _ in range(500):
        state = on.step()
    assert not state.holding_needle and state.jaw_rad == pytest.approx(math.radians(30.0))


def test_bad_input_raises_typed_errors(port: GraspProblem) -> None:
    q0 = _start(port)
    with pytest.raises(NeedleGuideError, match="outside the joint limits"):
        PsmSim(port.psm, port.limits, q0_psm=port.limits.upper + 0.1)
    sim = PsmSim(port.psm, port.limits, q0_psm=q0)
    with pytest.raises(NeedleGuideError, match="finite 4x4"):
        sim.servo_cp(np.full((4, 4), np.nan))
    with pytest.raises(NeedleGuideError, match="finite"):
        sim.servo_jaw(math.nan)


@pytest.mark.parametrize("periods", [4, 10])
def test_a_sub_rated_psm_closes_on_a_held_target_as_n_1khz_steps(port: GraspProblem, periods: int) -> None:
    """ClikOptions.every(n): one step of n ms shrinks the error as n 1 ms steps do, exactly for a constant J; the
    Jacobian changes along a ~14 mm move, hence 1 % of the start error. Keeping K = 200/s instead would shrink it
    by (1 - K n dt) = 0.2 at n = 4 against 0.8^4 = 0.41 (and diverge at n = 10)."""
    q0 = _start(port)
    T_goal = port.kin.fk(q0 + np.array([0.06, -0.05, 0.004, 0.08, -0.06, 0.05]))
    fine = PsmSim(port.psm, port.limits, q0_psm=q0)
    coarse = PsmSim(port.psm, port.limits, q0_psm=q0, options=ClikOptions().every(periods))
    assert coarse.dt_s == pytest.approx(periods * fine.dt_s)
    for sim in (fine, coarse):
        sim.servo_cp(T_goal)
    e0 = fine.state().tracking_error_m
    assert e0 > 5e-3
    for _ in range(200 // periods):
        for _ in range(periods):
            a = fine.step()
        b = coarse.step()
        assert b.t_s == pytest.approx(a.t_s)
        assert abs(a.tracking_error_m - b.tracking_error_m) < 0.01 * e0
    assert b.tracking_error_m < 1e-9 and b.tracking_error_rad < 1e-9  # both converge on the target
    assert ClikOptions().every(1) == ClikOptions()
    with pytest.raises(NeedleGuideError):
        ClikOptions().every(0)
