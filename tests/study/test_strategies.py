"""The strategies and the outcomes on a few generated stitches: each row is what executing its grasp with
CLIK says (app.sim.regrasp), the optimisers never do worse than where they start, and the oracle agrees."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.control.teleoperation import rotation_angle
from app.grasp.manifold import R_JAW_FLIP
from app.grasp.problem import GraspProblem
from app.grasp.rules import surgeon_rule_grasp
from app.sim.regrasp import regrasp_needed
from app.study.generator import load_study, stitch_scenario
from app.study.outcomes import ORACLE_GRID, oracle, run_stitch
from app.study.strategies import STRATEGIES, choose, grid_scan, hand_grasp

SEED = 1
SOLVABLE = (1, 5)  # seed 1's stitches where some grasp avoids a re-grasp (a 26 mm and a 19 mm needle)
HOPELESS = 0  # seed 1's stitch 0: no grasp in the usable range is feasible (the wrist cannot turn the needle)


@pytest.fixture(scope="module")
def problems():  # type: ignore[no-untyped-def]
    study = load_study()
    return {i: GraspProblem.from_scenario(stitch_scenario(study, SEED, i)) for i in (HOPELESS, *SOLVABLE)}


def test_every_strategy_chooses_a_grasp_in_the_usable_range(problems) -> None:  # type: ignore[no-untyped-def]
    for problem in problems.values():
        choices = choose(problem)
        assert [c.strategy for c in choices] == list(STRATEGIES)
        for c in choices:
            problem.manifold.check(c.z)
            assert pytest.approx(problem.cost.value(c.z)) == c.H or not math.isfinite(c.H)
        by = {c.strategy: c for c in choices}
        np.testing.assert_allclose(by["surgeon_rule"].z, [1 / 3, 0.0])
        assert by["surgeon_rule"].planning_time_s is None and by["global"].planning_time_s is not None


def test_descent_and_grids_do_no_worse_than_their_start(problems) -> None:  # type: ignore[no-untyped-def]
    for i in SOLVABLE:
        problem = problems[i]
        by = {c.strategy: c for c in choose(problem)}
        rule_H = problem.cost.value(surgeon_rule_grasp(problem.manifold))
        if math.isfinite(rule_H):
            assert rule_H >= by["local"].H
        scan = grid_scan(problem, 64)
        assert pytest.approx(float(np.min(scan.H))) == by["grid64"].H
        assert math.isfinite(by["global"].H) and by["global"].H <= 1.05 * by["grid64"].H


def _angle_to(problem: GraspProblem, R_arrive: np.ndarray, z: np.ndarray) -> float:
    """Angle between the tool's orientation holding z at the stitch start and R_arrive (either jaw)."""
    R = (problem.stitch.T_base_needle_at(0.0) @ problem.manifold.T_needle_tip(z))[:3, :3]
    return min(rotation_angle(R_arrive.T @ R), rotation_angle(R_arrive.T @ R @ R_JAW_FLIP))


def test_the_hand_holds_nearer_its_arrival_pose_than_the_rule_does(problems) -> None:  # type: ignore[no-untyped-def]
    """The hand model: the wrist straight and the roll at zero on the shaft that reaches the rule's point."""
    for problem in problems.values():
        z_rule = surgeon_rule_grasp(problem.manifold)
        T_target = problem.stitch.T_base_needle_at(0.0) @ problem.manifold.T_needle_tip(z_rule)
        q = problem.kin.ik(T_target).q.copy()
        q[3:] = 0.0
        R_arrive = problem.kin.fk(q)[:3, :3]
        z_hand = hand_grasp(problem)
        assert _angle_to(problem, R_arrive, z_hand) <= _angle_to(problem, R_arrive, z_rule) + 1e-9


def test_rows_are_the_clik_verdicts_and_the_oracle_agrees(problems) -> None:  # type: ignore[no-untyped-def]
    study = load_study()
    for i in SOLVABLE:
        out = run_stitch(i, stitch_scenario(study, SEED, i))
        assert [r["strategy"] for r in out.rows] == list(STRATEGIES)
        for row in out.rows[::2]:  # half of them, executed again independently
            if row["H"] is None:
                assert row["regrasp_needed"] and row["why"][0].startswith("infeasible")
                continue
            verdict = regrasp_needed(problems[i], np.array(row["z"]))
            assert verdict.needed == row["regrasp_needed"]
            assert verdict.peak_joint_speed_rad_s == pytest.approx(row["peak_joint_speed_rad_s"])
            assert 0.0 <= row["min_limit_margin"] <= 0.5
        assert out.oracle["solvable"] is True
        z_ok = np.array(out.oracle["z"])
        assert not regrasp_needed(problems[i], z_ok).needed
        cells = grid_scan(problems[i], ORACLE_GRID).z
        assert np.min(np.linalg.norm(cells - z_ok, axis=1)) < 1e-12  # a cell of the 64 x 64 grid


def test_a_hopeless_stitch_needs_a_regrasp_everywhere_without_execution(problems) -> None:  # type: ignore[no-untyped-def]
    problem = problems[HOPELESS]
    scan = grid_scan(problem, ORACLE_GRID)
    assert not np.any(np.isfinite(scan.H))
    verdict = oracle(problem, scan, {})
    assert verdict == {"solvable": False, "z": None, "executions": 0, "plan_rejected": 0}
    out = run_stitch(HOPELESS, stitch_scenario(load_study(), SEED, HOPELESS))
    assert all(r["regrasp_needed"] and r["peak_joint_speed_rad_s"] is None for r in out.rows)
