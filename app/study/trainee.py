"""The simulated trainee: reach-to-grasp episodes (:func:`app.sim.episode.run_episode`, the 1 kHz MTM, hand,
guidance, teleoperation and PSM in one process) on the study's stitches, once with guidance and once without.

Episode i takes the i-th stitch of the generator (same seed) that has a feasible global optimum z* (a stitch
with none gives the guidance no target; the stitch index is kept in the row). The trainee aims for the rule
of thumb plus Gaussian noise, drawn from the seed and the episode: n with sigma :data:`AIM_SIGMA_N` (1/20
of the arc, a few millimetres on these needles: where along the body one grips) and alpha with sigma
:data:`AIM_SIGMA_ALPHA_DEG` (the jaws' tilt to the needle plane, which the rule's "at right angles" leaves
loosest: judged by eye through a 2-D view). Normal noise: the sum of many small independent errors of hand
and eye; it is clipped to the needle and alpha's box. Both runs of an episode aim for the same grasp.

The outcome of a run: the grasp taken, whether that grasp's stitch needs a re-grasp (a grasp the
acceptance refuses needs one; else the executed stitch is judged by :func:`app.sim.regrasp.judge_execution`),
the time to grasp, the peak guidance force and |z - z*| (n and alpha in radians, as the box of eq. 12).
A run that cannot start (the PSM's start pose behind the aimed grasp outside the joint limits) has no
outcome (``regrasp_needed`` None, its ``error`` says why): the rates count the runs that ran, the paired
difference the episodes whose two runs both ran.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from app.errors import NeedleGuideError
from app.grasp.problem import GraspProblem
from app.grasp.rules import surgeon_rule_grasp
from app.models.descriptions import ScenarioDescription
from app.optimiser.global_search import global_optimise
from app.sim.episode import EpisodeConfig, run_episode
from app.sim.regrasp import judge_execution
from app.study.generator import StudyDescription, StudyError, stitch_scenario

__all__ = ["AIM_SIGMA_ALPHA_DEG", "AIM_SIGMA_N", "MAX_DRAWS_PER_EPISODE", "episode_row", "trainee_stitches"]

AIM_SIGMA_N = 0.05  # of the arc
AIM_SIGMA_ALPHA_DEG = 15.0
MAX_DRAWS_PER_EPISODE = 50  # stitches drawn per episode, on average, before the study gives up
_AIM_STREAM = 1  # the aim's random stream, apart from the generator's


def trainee_stitches(study: StudyDescription, seed: int, episodes: int) -> list[tuple[int, ScenarioDescription]]:
    """(stitch index, scenario) of the first ``episodes`` stitches with a feasible global optimum."""
    if episodes <= 0:
        raise StudyError(f"--episodes must be a positive integer, got {episodes}")
    found: list[tuple[int, ScenarioDescription]] = []
    for index in range(episodes * MAX_DRAWS_PER_EPISODE):
        scenario = stitch_scenario(study, seed, index)
        if global_optimise(GraspProblem.from_scenario(scenario).cost).best is not None:
            found.append((index, scenario))
            if len(found) == episodes:
                return found
    raise StudyError(f"fewer than {episodes} of {episodes * MAX_DRAWS_PER_EPISODE} stitches have a feasible grasp")


def _aim(problem: GraspProblem, seed: int, index: int) -> np.ndarray:
    rng = np.random.default_rng([int(seed), int(index), _AIM_STREAM])
    rule = surgeon_rule_grasp(problem.manifold)
    noise = rng.normal(0.0, [AIM_SIGMA_N, math.radians(AIM_SIGMA_ALPHA_DEG)])
    m = problem.manifold
    return np.clip(rule + noise, [0.0, m.alpha_min], [1.0, m.alpha_max])


def _run(problem: GraspProblem, z_star: np.ndarray, z_aim: np.ndarray, guided: bool) -> dict[str, Any]:
    try:
        result = run_episode(problem, z_star, z_aim, EpisodeConfig(guidance=guided))
    except NeedleGuideError as exc:  # e.g. the aimed grasp unreachable at the stitch start
        return {"error": str(exc), "z_taken": None, "regrasp_needed": None, "why": [str(exc)],
                "time_to_grasp_s": None, "peak_force_N": None, "z_error": None}  # fmt: skip
    acceptance, execution = result.attempt.acceptance, result.attempt.execution
    if execution is None:
        needed, why = True, [f"grasp refused: {acceptance.message}"]
    else:
        verdict = judge_execution(execution, grasp_distance_m=problem.manifold.grasp_distance_m)
        needed, why = verdict.needed, list(verdict.why)
    z_taken = np.asarray(result.z_taken, dtype=float)
    return {
        "error": None,
        "z_taken": [float(v) for v in z_taken],
        "accepted": result.accepted,
        "regrasp_needed": needed,
        "why": why,
        "time_to_grasp_s": float(result.t_s[-1]),
        "peak_force_N": float(np.max(result.force_N)),
        "z_error": float(np.linalg.norm(z_taken - z_star)),
    }


def episode_row(item: tuple[int, int, int, dict[str, Any]]) -> dict[str, Any]:
    """One episode, from (episode, stitch index, seed, scenario as a dict): picklable for worker processes."""
    episode, index, seed, data = item
    scenario = ScenarioDescription.model_validate(data)
    problem = GraspProblem.from_scenario(scenario)
    best = global_optimise(problem.cost).best
    if best is None:
        raise StudyError(f"stitch {index} has no feasible grasp")
    z_star = np.asarray(best.z, dtype=float)
    z_aim = _aim(problem, seed, index)
    return {
        "episode": episode,
        "index": index,
        "scenario": scenario.name,
        "needle": scenario.needle,
        "z_star": [float(v) for v in z_star],
        "z_aim": [float(v) for v in z_aim],
        "guided": _run(problem, z_star, z_aim, True),
        "unguided": _run(problem, z_star, z_aim, False),
    }
