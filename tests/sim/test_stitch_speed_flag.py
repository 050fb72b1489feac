"""The near-singular speed flag: a revolute joint faster than the dVRK's maximum, judged per joint."""

from __future__ import annotations

import numpy as np
import pytest

from app.grasp import GraspProblem
from app.services.grasp import stitch_outcome
from app.sim.stitch_execution import DVRK_PSM_MAX_JOINT_SPEED, execute_grasp, stitch_figures
from tests.sim.test_stitch_figures import _run


def test_the_dvrk_maxima_are_180_and_1080_degrees_per_second() -> None:
    np.testing.assert_allclose(np.degrees(DVRK_PSM_MAX_JOINT_SPEED[[0, 1, 3, 4, 5]]), [180, 180, 1080, 1080, 1080])


def test_a_spike_below_the_wrist_maximum_is_clear_and_above_the_outer_maximum_is_flagged() -> None:
    run = _run()  # joint 4 (roll) spikes to 12 rad/s < 6 pi; joint 3 (prismatic) to 20 m/s, never judged
    figures = stitch_figures(run)
    assert figures.near_singular_joint is None
    assert figures.near_singular_speed_rad_s == pytest.approx(12.0) and figures.near_singular_limit_rad_s == 6 * np.pi
    run.qdot[700, 1] = 4.0  # joint 2 (pitch) at 4 rad/s: 1.27 of its pi rad/s, the largest fraction
    figures = stitch_figures(run)
    assert figures.near_singular_joint == 2
    assert figures.near_singular_speed_rad_s == pytest.approx(4.0) and figures.near_singular_limit_rad_s == np.pi
    assert figures.peak_joint_speed_joint == 4  # the fastest joint is not the one nearest its maximum


def test_bad_maxima_are_refused() -> None:
    with pytest.raises(ValueError, match="6 finite speeds"):
        stitch_figures(_run(), max_speed=[1.0] * 5)
    with pytest.raises(ValueError, match="6 finite speeds"):
        stitch_figures(_run(), max_speed=[1.0, 1.0, 0.0, 1.0, 1.0, 1.0])


def test_a_real_stitch_of_experiment_1_is_near_singular_on_the_outer_yaw(exp1: GraspProblem) -> None:
    """Experiment 1 from [0.1, -0.44]: the outer yaw needs about 6 rad/s (twice 180 deg/s) as the roll saturates."""
    execution = execute_grasp(exp1, [0.1, -0.44])
    outcome = stitch_outcome(execution, (0.1, -0.44), stamp=1.0)
    assert outcome.near_singular and outcome.near_singular_joint == 1
    assert outcome.near_singular_limit_rad_s == pytest.approx(np.pi)
    assert outcome.near_singular_speed_rad_s == pytest.approx(float(np.max(np.abs(execution.run.qdot[:, 0]))))
    assert outcome.near_singular_speed_rad_s is not None and outcome.near_singular_speed_rad_s > np.pi
