"""The paper's claims (Section VI) on the presets paper-exp1 / paper-exp2."""

from __future__ import annotations

import numpy as np
import pytest

from app.grasp import Branch, GraspProblem
from app.grasp.cost import ROLL_TURNS
from app.sim.experiments import EXPERIMENTS, run_experiment


@pytest.fixture(scope="module")
def exp1_result() -> dict:
    return run_experiment(1)


@pytest.fixture(scope="module")
def exp3_result() -> dict:
    return run_experiment(3)


def test_exp1_grasp_is_infeasible_because_of_the_roll_on_every_branch_that_starts_inside(exp1) -> None:
    z = np.array(EXPERIMENTS[1].grasp)
    starting = []
    for flip in (False, True):
        for turns in ROLL_TURNS:
            tr = exp1.cost.trajectory(z, Branch(flip, turns))
            assert not tr.feasible
            if tr.starts_inside:
                starting.append(tr)
                assert tr.reason is not None and "joint 4 (outer_roll)" in tr.reason
                assert tr.fail_sample > 0  # it hits the limit during the stitch, not at the grasp
    assert starting


def test_exp1_saturates_the_roll_and_the_tip_leaves_the_path(exp1_result: dict) -> None:
    assert exp1_result["joint_limit_hit"]
    assert exp1_result["saturated_joints"] == [4]
    slot = exp1_result["saturation_slots"][0]
    assert 0.5 < slot["t_start_s"] < slot["t_end_s"]
    assert exp1_result["max_tracking_error_m"] > 1e-3
    assert exp1_result["max_orientation_error_rad"] > 0.1


def test_exp3_optimiser_improves_z0_and_its_stitch_touches_no_limit(exp3_result: dict) -> None:
    opt = exp3_result["optimisation"]
    assert opt["converged"]
    assert opt["H_opt"] < opt["H0"]
    assert np.all(np.diff(opt["history"]["H"]) <= 0)
    assert not exp3_result["optimal"]["joint_limit_hit"]
    assert exp3_result["optimal"]["min_limit_margin"] > 0.02
    assert exp3_result["optimal"]["max_tracking_error_m"] < 1e-4


def test_exp3_optimum_keeps_clear_of_the_limit_exp1_hits(exp3_result: dict) -> None:
    problem = GraspProblem.from_name("paper-exp1")
    tr = problem.cost.trajectory(exp3_result["z_opt"])
    assert tr.feasible
    assert np.max(tr.q[:, 3]) < problem.limits.upper[3] - np.radians(10)
