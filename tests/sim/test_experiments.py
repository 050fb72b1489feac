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


@pytest.fixture(scope="module")
def exp2_result() -> dict:
    return run_experiment(2)


def test_exp2_grasp_is_feasible_but_passes_near_a_singularity(exp2_result: dict) -> None:
    assert exp2_result["planned_feasible"]
    assert not exp2_result["joint_limit_hit"]
    assert exp2_result["max_tracking_error_m"] < 1e-3  # the path is followed: speed, not saturation
    problem = GraspProblem.from_name("paper-exp2", samples=201)
    tr = problem.cost.trajectory(exp2_result["grasp"])
    q2_gap = np.min(np.abs(np.pi / 2 - np.abs(tr.q[:, 1])))
    q5_gap = np.min(np.abs(np.pi / 2 - np.abs(tr.q[:, 4])))
    assert min(q2_gap, q5_gap) < np.radians(6)  # det J has cos(q2) cos(q5) factors


def test_exp3_peak_joint_speed_is_ten_times_below_exp2(exp2_result: dict, exp3_result: dict) -> None:
    ratio = exp2_result["peak_joint_speed_rad_s"] / exp3_result["optimal"]["peak_joint_speed_rad_s"]
    assert ratio >= 10.0, ratio


FIELDS = {"name", "z", "feasible", "reason", "joint_limit_hit", "peak_joint_speed_rad_s", "max_tracking_error_m"}


def _rows(rows: list[dict]) -> dict[str, dict]:
    for row in rows:
        assert FIELDS | {"regrasp_needed"} <= set(row), sorted(row)
    return {row["name"]: row for row in rows}


def test_exp3_comparison_at_the_papers_pace_every_grasp_outruns_the_dvrk(exp3_result: dict) -> None:
    rows = _rows(exp3_result["comparisons"])
    assert list(rows) == ["paper_z0", "surgeon_rule", "mid_needle", "unguided_hand", "optimum"]
    assert rows["optimum"]["z"] == exp3_result["z_opt"] and rows["surgeon_rule"]["z"] == pytest.approx([1 / 3, 0.0])
    # The paper's 11 cm needle turned through 180 deg in 1 s: the outer yaw passes 180 deg/s for every grasp.
    for row in rows.values():
        assert row["regrasp_needed"] and any("joint 1 at" in why for why in row["regrasp_why"])
    assert "No grasp compared here has a re-grasp that z* avoids" in exp3_result["comparisons_summary"]
    mid = rows["mid_needle"]
    assert not mid["feasible"] and mid["joint_limit_hit"] and mid["max_tracking_error_m"] > 1e-2
    assert not rows["optimum"]["joint_limit_hit"] and rows["optimum"]["max_tracking_error_m"] < 1e-4


def test_exp3_comparison_at_2s_mid_needle_needs_a_regrasp_z_star_does_not(exp3_result: dict) -> None:
    paced = exp3_result["comparisons_paced"]
    rows = _rows(paced["comparisons"])
    assert paced["duration_s"] == 2.0 and not rows["optimum"]["regrasp_needed"]
    assert rows["mid_needle"]["regrasp_needed"] and paced["worst"] == "mid_needle"
    assert "joint 3 (outer_insertion)" in rows["mid_needle"]["reason"]
    assert "z* needs no re-grasp, but mid_needle" in paced["summary"]
    assert rows["optimum"]["speed_limit_exceeded_joint"] is None  # at half the paper's pace, within the dVRK maxima


@pytest.mark.parametrize("scenario", ["sh26-port", "ps2-port"])
def test_exp3_comparison_on_the_realistic_scenarios(exp3_result: dict, scenario: str) -> None:
    block = exp3_result["comparisons_realistic"][scenario]
    rows = _rows(block["comparisons"])
    problem = GraspProblem.from_name(scenario)
    assert problem.manifold.n_min <= rows["optimum"]["z"][0] <= problem.manifold.n_max
    assert rows["paper_z0"]["regrasp_needed"] and "outside the usable grasp range" in rows["paper_z0"]["reason"]
    assert not rows["optimum"]["regrasp_needed"] and block["summary"].startswith(f"{scenario}, stitch over 2 s")
