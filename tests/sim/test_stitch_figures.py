"""The figures a stitch outcome carries for the records: known answers on a hand-made run, then a real one."""

from __future__ import annotations

import numpy as np
import pytest

from app.bus.schemas import StitchOutcome, decode, encode
from app.grasp import GraspProblem
from app.grasp.cost import JointLimits
from app.services.grasp import stitch_outcome
from app.sim.clik import StitchExecution
from app.sim.stitch_execution import execute_grasp, stitch_figures

LIMITS = JointLimits(
    names=("j1", "j2", "j3", "j4", "j5", "j6"),
    lower=np.array([-1.0, -1.0, 0.0, -2.0, -1.0, -1.0]),
    upper=np.array([1.0, 1.0, 0.2, 2.0, 1.0, 1.0]),
    revolute=np.array([True, True, False, True, True, True]),
)


def _run() -> StitchExecution:
    """1 s at 1 kHz: joint 5 ramps to 0.9 rad (margin 0.05 of its range), joint 3 to 0.195 m (margin 0.025,
    the smallest, at the end); joint 4 spikes to -12 rad/s at one instant and joint 3 to 20 m/s (prismatic)."""
    t = np.linspace(0.0, 1.0, 1001)
    q = np.zeros((1001, 6))
    q[:, 2] = 0.1 + 0.095 * t
    q[:, 4] = 0.9 * t
    qdot = np.zeros((1001, 6))
    qdot[:, 2], qdot[:, 4] = 0.095, 0.9
    qdot[437, 3] = -12.0
    qdot[600, 2] = 20.0
    zeros = np.zeros((1001, 3))
    return StitchExecution(t, q, qdot, zeros, zeros, np.zeros(1001), np.zeros(1001), np.zeros((1001, 6), bool), LIMITS)


def test_known_margin_and_peak_speed() -> None:
    figures = stitch_figures(_run(), samples=11)
    assert not figures.joint_limit_hit
    assert figures.min_limit_margin == pytest.approx(0.025) and figures.min_limit_margin_joint == 3
    assert figures.peak_joint_speed_rad_s == pytest.approx(12.0) and figures.peak_joint_speed_joint == 4
    assert figures.t_s.tolist() == pytest.approx([k / 10 for k in range(11)])
    assert np.allclose(figures.q[-1], [0.0, 0.0, 0.195, 0.0, 0.9, 0.0])
    # The spike at t = 0.437 s falls between the samples at 0.4 and 0.5; the envelope keeps it at 0.5.
    assert figures.speed[5, 3] == pytest.approx(12.0) and figures.speed[4, 3] == 0.0
    assert figures.speed[6, 2] == pytest.approx(20.0)
    assert np.array_equal(figures.lower, LIMITS.lower) and np.array_equal(figures.upper, LIMITS.upper)


def test_a_joint_at_its_limit_has_zero_margin() -> None:
    run = _run()
    run.q[300:400, 0] = 1.0  # joint 1 held at its upper limit
    run.saturated[300:400, 0] = True
    figures = stitch_figures(run)
    assert figures.joint_limit_hit and figures.min_limit_margin == 0.0 and figures.min_limit_margin_joint == 1
    assert len(figures.t_s) == 101


def test_outcome_of_a_real_stitch_carries_the_figures(exp1: GraspProblem) -> None:
    """Experiment 1's grasp saturates joint 4 (docs/grasp-optimiser.md): margin 0 on joint 4."""
    execution = execute_grasp(exp1, [0.15, 0.0])
    outcome = stitch_outcome(execution, (0.15, 0.0), stamp=1.0)
    summary = execution.summary()
    assert outcome.joint_limit_hit and not outcome.success
    assert outcome.min_limit_margin == 0.0 and outcome.min_limit_margin_joint == 4
    assert outcome.peak_joint_speed_rad_s == pytest.approx(summary["peak_joint_speed_rad_s"])
    assert outcome.peak_joint_speed_joint == summary["peak_joint_speed_joint"]
    assert outcome.trace is not None and len(outcome.trace.t_s) == 101
    assert outcome.peak_joint_speed_rad_s is not None
    assert max(max(row) for row in outcome.trace.speed) >= outcome.peak_joint_speed_rad_s - 1e-9
    assert decode(StitchOutcome, encode(outcome), key="needleguide/stitch/outcome") == outcome
