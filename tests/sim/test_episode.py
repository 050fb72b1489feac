"""The reach-to-grasp episode with and without guidance (experiment 3, Fig. 7c), on sh26-port.

paper-exp1's PSM placement is being revised, so the closed loop is tested on the realistic scenario;
the same code runs experiment 3 on paper-exp1 (``needleguide experiment 3``).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.control.grasp_acceptance import DEFAULT_CAPTURE_ANGLE_RAD, DEFAULT_CAPTURE_POSITION_M
from app.grasp import GraspProblem
from app.optimiser import projected_gradient_descent
from app.sim.episode import EpisodeConfig, EpisodeResult, grasp_pose_distance, run_episode

# The hand's intention: near the optimum along the needle (1 mm away) but with the jaws tilted 60 degrees
# away, a grasp whose stitch drives the wrist yaw (joint 6) into its limit.
Z_INTENDED = np.array([0.15, 0.6])


Episodes = tuple[GraspProblem, np.ndarray, EpisodeResult, EpisodeResult]


@pytest.fixture(scope="module")
def episodes() -> Episodes:
    problem = GraspProblem.from_name("sh26-port")
    z_star = projected_gradient_descent(problem.cost, problem.z0).z
    guided = run_episode(problem, z_star, Z_INTENDED, EpisodeConfig(guidance=True))
    unguided = run_episode(problem, z_star, Z_INTENDED, EpisodeConfig(guidance=False))
    return problem, z_star, guided, unguided


def test_intention_is_outside_the_capture_tolerance_of_the_optimum(episodes: Episodes) -> None:
    problem, z_star, _, _ = episodes
    _, angle = grasp_pose_distance(problem, Z_INTENDED, z_star)
    assert angle > 3.0 * DEFAULT_CAPTURE_ANGLE_RAD  # otherwise the episode could not show the cue's effect


def test_guidance_force_is_largest_at_the_start_and_falls_near_the_optimum(episodes: Episodes) -> None:
    _, _, guided, _ = episodes
    force = guided.force_N
    quarter = len(force) // 4
    assert force[:quarter].mean() > 3.0 * force[-quarter:].mean()
    assert np.argmax(force) < quarter
    assert force.max() <= 3.0 + 1e-9  # the safety cap holds
    assert guided.distance_m[-1] < 0.25 * guided.distance_m[0]
    # The force falls with closeness: correlated with the distance to the target.
    assert np.corrcoef(force[quarter:], guided.distance_m[quarter:])[0, 1] > 0.8


def test_with_guidance_the_grasp_taken_is_within_tolerance_of_z_star(episodes: Episodes) -> None:
    problem, z_star, guided, _ = episodes
    assert guided.accepted, guided.attempt.acceptance.message
    d_m, d_rad = grasp_pose_distance(problem, guided.z_taken, z_star)
    assert d_m < DEFAULT_CAPTURE_POSITION_M and d_rad < DEFAULT_CAPTURE_ANGLE_RAD
    assert guided.attempt.execution is not None
    assert not guided.attempt.execution.run.joint_limit_hit
    assert not guided.mtm_limit_events and not any(guided.psm_saturation_steps)


def test_without_guidance_the_hand_grasps_where_it_intended(episodes: Episodes) -> None:
    problem, z_star, _, unguided = episodes
    assert not np.any(unguided.force_N)
    assert unguided.accepted, unguided.attempt.acceptance.message
    d_m, d_rad = grasp_pose_distance(problem, unguided.z_taken, Z_INTENDED)
    assert d_m < 0.5e-3 and d_rad < math.radians(2.0)
    _, from_star = grasp_pose_distance(problem, unguided.z_taken, z_star)
    assert from_star > 3.0 * DEFAULT_CAPTURE_ANGLE_RAD
    assert unguided.attempt.execution is not None
    assert unguided.attempt.execution.run.joint_limit_hit  # what the guidance spared the surgeon
    assert 6 in unguided.attempt.execution.run.saturated_joints


def test_sim_psm_tracks_the_teleoperation_commands(episodes: Episodes) -> None:
    _, _, guided, unguided = episodes
    for result in (guided, unguided):
        assert np.max(result.psm_tracking_error_m) < 2e-4
        assert np.max(result.misalignment_rad) < math.radians(10.0)


def test_json_block_is_downsampled_to_100_hz(episodes: Episodes) -> None:
    _, _, guided, _ = episodes
    block = guided.downsampled(100.0)
    assert len(block["t_s"]) == len(block["force_N"]) == len(block["distance_m"])
    assert np.allclose(np.diff(block["t_s"]), 0.01)
    assert block["accepted"] is True and block["stitch"]["joint_limit_hit"] is False
