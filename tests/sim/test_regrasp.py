"""regrasp_needed: the four rules (infeasible, a joint clipped, the dVRK speed maximum, off the path), bus-free."""

from __future__ import annotations

import pytest

from app.errors import InvalidGraspError
from app.grasp import GraspProblem
from app.grasp.rules import surgeon_rule_grasp
from app.sim.regrasp import MAX_PATH_DEVIATION_M, regrasp_needed


def test_a_clean_stitch_needs_no_regrasp(port: GraspProblem) -> None:
    verdict = regrasp_needed(port, surgeon_rule_grasp(port.manifold))
    assert verdict.feasible and not verdict.needed and verdict.why == ()
    assert verdict.joint_limit_hit is False and verdict.speed_limit_exceeded_joint is None
    assert verdict.max_tracking_error_m is not None and verdict.max_tracking_error_m < MAX_PATH_DEVIATION_M
    assert verdict.as_dict()["regrasp_needed"] is False


def test_an_infeasible_grasp_that_clips_the_wrist_needs_a_regrasp(port: GraspProblem) -> None:
    verdict = regrasp_needed(port, [0.15, 0.6])
    assert verdict.needed and not verdict.feasible and verdict.joint_limit_hit
    assert verdict.why[0].startswith("infeasible: joint 6") and "joints [6] clipped" in verdict.why[1]


def test_the_papers_fast_stitch_outruns_the_dvrk_outer_yaw_and_mid_needle_leaves_the_path(exp1: GraspProblem) -> None:
    fast = regrasp_needed(exp1, [0.0, 0.0])
    assert fast.needed and fast.feasible and fast.speed_limit_exceeded_joint == 1
    assert fast.why == (fast.why[0],) and "exceeds the dVRK PSM maximum 3.14 rad/s" in fast.why[0]
    off = regrasp_needed(exp1, [0.5, 0.0])
    assert any("the needle leaves the path by" in why for why in off.why)
    assert off.max_tracking_error_m is not None and off.max_tracking_error_m > 10 * MAX_PATH_DEVIATION_M


def test_the_path_rule_uses_its_threshold_and_a_grasp_outside_the_box_is_refused(port: GraspProblem) -> None:
    strict = regrasp_needed(port, [0.4, 0.0], max_deviation_m=1e-9)
    assert strict.needed and strict.why[0].startswith("the needle leaves the path")
    with pytest.raises(InvalidGraspError, match="outside the grasp box"):
        regrasp_needed(port, [0.05, 0.0])  # at the swage: outside the usable range
