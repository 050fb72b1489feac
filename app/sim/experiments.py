"""The paper's three experiments (Section VI), reproduced on the presets ``paper-exp1``/``paper-exp2``.

1. A grasp that drives the roll joint into its limit: with saturation the tip leaves the path.
2. A nearby stitch that brings the robot close to a singularity: large joint speeds.
3. From z0 on experiment 1's stitch the optimiser finds z*, whose stitch touches no limit. Then the
   reach-to-grasp episode of :mod:`app.sim.episode` (Fig. 7c): a simulated hand intending
   ``EXP3_INTENDED_GRASP`` reaches with and without guidance to z*; the grasp each takes and the
   stitch that follows are reported. Then the comparison of :mod:`app.sim.comparisons` on experiment
   1's own stitch (at the paper's pace and at :data:`PACED_DURATION_S`) and on the realistic
   scenarios :data:`REALISTIC_COMPARISONS`: which grasps a surgeon might make need a re-grasp.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from app.errors import NeedleGuideError
from app.grasp.problem import GraspProblem
from app.optimiser.descent import DescentResult, projected_gradient_descent
from app.optimiser.global_search import global_optimise
from app.sim.comparisons import comparison_block, with_duration
from app.sim.episode import EpisodeConfig, grasp_pose_distance, run_episode
from app.sim.stitch_execution import GraspExecution, execute_grasp

__all__ = [
    "EXP3_INTENDED_GRASP",
    "EXPERIMENTS",
    "PACED_DURATION_S",
    "REALISTIC_COMPARISONS",
    "ExperimentSpec",
    "comparisons",
    "guidance_episodes",
    "optimisation_summary",
    "run_experiment",
]

# The simulated surgeon's intention in experiment 3: the habit the paper describes (towards the tail,
# about normal to the needle plane, z0 = [0, 0]) with the jaws tilted by 0.5 rad (29 deg), so that it
# lies outside the 10 degree capture tolerance of the paper's z* = [0, -0.138] and the cue shows.
EXP3_INTENDED_GRASP = (0.0, 0.5)
EPISODE_SERIES_RATE_HZ = 100.0
# The stitch of experiment 1 executed over 2 s (sh26-port's pace) besides the paper's 1 s: the paper's
# 11 cm needle turned through 180 deg in 1 s drives the outer yaw past the dVRK's 180 deg/s whatever the grasp.
PACED_DURATION_S = 2.0
REALISTIC_COMPARISONS = ("sh26-port", "ps2-port")  # the 26 mm 1/2-circle and the 19 mm 3/8-circle needle


@dataclass(frozen=True)
class ExperimentSpec:
    number: int
    scenario: str
    grasp: tuple[float, float]  # the grasp executed (experiment 3: the optimiser's start z0)
    title: str


EXPERIMENTS: dict[int, ExperimentSpec] = {
    1: ExperimentSpec(1, "paper-exp1", (0.15, 0.0), "Experiment 1: joint limit"),
    2: ExperimentSpec(2, "paper-exp2", (0.0, 0.0), "Experiment 2: near singularity"),
    3: ExperimentSpec(3, "paper-exp1", (0.0, 0.0), "Experiment 3: optimal grasp"),
}


def optimisation_summary(res: DescentResult, samples: int) -> dict[str, Any]:
    """The ``needleguide optimise --json`` fields of one descent."""
    return {
        "z_opt": [float(v) for v in res.z],
        "H_opt": float(res.H) if np.isfinite(res.H) else None,
        "z0": [float(v) for v in res.z0],
        "H0": float(res.H0) if np.isfinite(res.H0) else None,
        "iterations": res.iterations,
        "converged": res.converged,
        "stop_reason": res.stop_reason,
        "wall_time_s": res.wall_time_s,
        "time_per_step_s": res.time_per_step_s,
        "evaluations": res.evaluations,
        "samples": samples,
        "branch": res.branch.as_dict() if res.branch else None,
        "local_minima": [
            {"z": [float(v) for v in res.z], "H": float(res.H), "branch": res.branch.as_dict() if res.branch else None}
        ]
        if np.isfinite(res.H)
        else [],
        "history": {"z": res.history_z, "H": res.history_H},
    }


def _plots(execution: GraspExecution, problem: GraspProblem, directory: Path, prefix: str, title: str) -> list[str]:
    from app.reports.plots import plot_execution, plot_paths  # matplotlib only when plotting

    paths = plot_execution(execution.run, directory, prefix, title)
    paths.append(
        plot_paths(execution.run, problem.stitch.T_world_base, directory / f"{prefix}_path.png", f"{title}: tip path")
    )
    return [str(p) for p in paths]


def guidance_episodes(
    problem: GraspProblem, z_star: Any, z_intended: Any, plots_dir: Path | None = None
) -> tuple[dict[str, Any], dict[str, Any], list[str]]:
    """The ``"guidance"`` and ``"no_guidance"`` blocks of experiment 3 (series at 100 Hz) and plots."""
    blocks: list[dict[str, Any]] = []
    plots: list[str] = []
    for guided in (True, False):
        try:
            result = run_episode(problem, z_star, z_intended, EpisodeConfig(guidance=guided))
        except NeedleGuideError as exc:  # e.g. z* unreachable at the stitch start: say so, keep the rest
            blocks.append(
                {
                    "error": str(exc),
                    **{key: [] for key in ("t_s", "force_N", "distance_m", "psm_distance_m")},
                    "z_intended": [float(v) for v in z_intended],
                    "z_taken": None,
                    "accepted": False,
                    "stitch": None,
                }
            )
            continue
        block = result.downsampled(EPISODE_SERIES_RATE_HZ)
        for key, z_ref in (("from_z_star", z_star), ("from_intended", z_intended)):
            d_m, d_rad = grasp_pose_distance(problem, result.z_taken, z_ref)
            block[f"z_taken_{key}"] = {"mm": d_m * 1e3, "deg": float(np.degrees(d_rad))}
        blocks.append(block)
        if guided and plots_dir is not None:
            from app.reports.plots import plot_force_profile

            path = plot_force_profile(
                result.t_s.tolist(), result.force_N.tolist(), plots_dir / "exp3_guidance_force.png",
                "Experiment 3: guidance force felt by the operator (Fig. 7c)", label="|f| guidance",
                distance_m=result.distance_m.tolist(),
            )  # fmt: skip
            plots.append(str(path))
    return blocks[0], blocks[1], plots


def comparisons(problem: GraspProblem, z_star: Any, z_hand: Any, plots_dir: Path | None = None) -> dict[str, Any]:
    """Experiment 3's ``comparisons`` fields: on its own stitch, paced, and on the realistic scenarios."""
    own = comparison_block(problem, z_star, z_hand=z_hand, plots_dir=plots_dir, prefix="exp3_cmp")
    paced = comparison_block(
        with_duration(problem, PACED_DURATION_S), z_star, z_hand=z_hand, plots_dir=plots_dir, prefix="exp3_cmp_2s"
    )
    realistic = {}
    for name in REALISTIC_COMPARISONS:
        other = GraspProblem.from_name(name)
        best = global_optimise(other.cost).best
        if best is None:
            raise NeedleGuideError(f"no feasible grasp on scenario '{name}'")
        realistic[name] = comparison_block(other, best.z, plots_dir=plots_dir, prefix=f"cmp_{name}")
    return {
        "comparisons": own["comparisons"],
        "comparisons_worst": own["worst"],
        "comparisons_summary": own["summary"],
        "comparisons_paced": paced,
        "comparisons_realistic": realistic,
        "comparison_plots": own["plots"] + paced["plots"] + [p for b in realistic.values() for p in b["plots"]],
    }


def run_experiment(number: int, plots_dir: Path | None = None) -> dict[str, Any]:
    """Run experiment 1, 2 or 3; returns the JSON contract of ``needleguide experiment``."""
    if number not in EXPERIMENTS:
        raise ValueError(f"experiment must be 1, 2 or 3, got {number}")
    spec = EXPERIMENTS[number]
    problem = GraspProblem.from_name(spec.scenario)
    plots: list[str] = []
    if number in (1, 2):
        execution = execute_grasp(problem, spec.grasp)
        out: dict[str, Any] = {"experiment": number, "scenario": spec.scenario, **execution.summary()}
        if plots_dir is not None:
            plots = _plots(execution, problem, plots_dir, f"exp{number}", spec.title)
        out["plots"] = plots
        return out

    res = projected_gradient_descent(problem.cost, spec.grasp)
    initial = execute_grasp(problem, spec.grasp)
    optimal = execute_grasp(problem, res.z)
    if plots_dir is not None:
        from app.reports.plots import plot_optimisation

        plots.append(
            str(plot_optimisation(res.history_z, res.history_H, plots_dir / "exp3_optimisation.png", spec.title))
        )
        plots += _plots(initial, problem, plots_dir, "exp3_initial", f"{spec.title} (z0)")
        plots += _plots(optimal, problem, plots_dir, "exp3_optimal", f"{spec.title} (z*)")
    guided, unguided, episode_plots = guidance_episodes(problem, res.z, np.array(EXP3_INTENDED_GRASP), plots_dir)
    plots += episode_plots
    z_hand = unguided.get("z_taken") or list(EXP3_INTENDED_GRASP)
    compared = comparisons(problem, res.z, problem.manifold.clip(np.array(z_hand, dtype=float)), plots_dir)
    plots += compared.pop("comparison_plots")
    return {
        "experiment": 3,
        "scenario": spec.scenario,
        "z0": [float(v) for v in spec.grasp],
        "z_opt": [float(v) for v in res.z],
        "optimisation": optimisation_summary(res, problem.stitch.n_samples),
        "initial": initial.summary(),
        "optimal": optimal.summary(),
        "guidance": guided,
        "no_guidance": unguided,
        **compared,
        "plots": plots,
    }
