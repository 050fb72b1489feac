"""Stitch execution with CLIK and joint saturation."""

from __future__ import annotations

import numpy as np

from app.optimiser import projected_gradient_descent
from app.sim.clik import min_jerk, min_jerk_at
from app.sim.stitch_execution import execute_grasp


def test_min_jerk_law() -> None:
    t = np.linspace(0, 2.0, 2001)
    s, ds = min_jerk(t, 2.0)
    assert s[0] == 0 and s[-1] == 1
    assert ds.max() * 2.0 == np.float64(1.875)
    np.testing.assert_allclose(np.gradient(s, t)[5:-5], ds[5:-5], atol=1e-5)


def test_min_jerk_at_one_time_is_the_same_law() -> None:
    t = np.linspace(-0.5, 2.5, 3001)  # before, during and after the 2 s law
    s, ds = min_jerk(t, 2.0)
    at = np.array([min_jerk_at(float(ti), 2.0) for ti in t])
    np.testing.assert_allclose(at[:, 0], s, rtol=0.0, atol=1e-14)
    np.testing.assert_allclose(at[:, 1], ds, rtol=0.0, atol=1e-14)
    assert min_jerk_at(-1.0, 2.0) == (0.0, 0.0) and min_jerk_at(3.0, 2.0) == (1.0, 0.0)


def test_feasible_grasp_is_tracked_without_saturation(port) -> None:
    res = projected_gradient_descent(port.cost, [0.2, -0.4])
    execution = execute_grasp(port, res.z)
    summary = execution.summary()
    assert not summary["joint_limit_hit"]
    assert summary["max_tracking_error_m"] < 1e-4
    assert summary["min_limit_margin"] > 0
    # CLIK follows the planned IK branch: s = 0, 1/2, 1 fall at t = 0, T/2, T under min-jerk.
    planned = execution.plan.q
    run = execution.run
    for k_plan, k_run in ((0, 0), (len(planned) // 2, len(run.t_s) // 2), (-1, -1)):
        np.testing.assert_allclose(run.q[k_run], planned[k_plan], atol=1e-3)


def test_infeasible_grasp_saturates_and_leaves_the_path(exp1) -> None:
    execution = execute_grasp(exp1, [0.15, 0.0])
    s = execution.summary()
    assert s["joint_limit_hit"]
    assert s["saturated_joints"]
    assert s["max_tracking_error_m"] > 1e-3
    slot = s["saturation_slots"][0]
    assert 0.0 <= slot["t_start_s"] < slot["t_end_s"] <= exp1.stitch.duration_s
