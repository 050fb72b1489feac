"""Experiment 3's comparison: would the grasps a surgeon might make force a re-grasp where z* does not?

Each grasp's stitch is executed with CLIK and judged by :func:`app.sim.regrasp.regrasp_needed`. The grasps:
the paper's z0, the surgeon's rule of thumb (:func:`app.grasp.rules.surgeon_rule_grasp`), mid-needle,
the edges of the usable range (on a needle that has one), the unguided hand's grasp (when given) and z*.
A grasp outside the box of eq. (12) is listed as such, not executed. The ``summary`` says in plain words
which grasps need a re-grasp and whether z* does.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from app.grasp.problem import GraspProblem
from app.grasp.rules import SURGEON_RULE_ALPHA_RAD, SURGEON_RULE_N
from app.kinematics.se3 import Array
from app.sim.regrasp import RegraspVerdict, execute_and_judge
from app.sim.stitch_execution import GraspExecution

__all__ = ["Comparison", "compare_grasps", "comparison_block", "comparison_grasps", "with_duration"]


@dataclass(frozen=True)
class Comparison:
    name: str
    z: Array
    verdict: RegraspVerdict | None  # None: outside the box of eq. (12), not executed
    execution: GraspExecution | None
    out_of_range: str | None = None

    def row(self) -> dict[str, Any]:
        if self.verdict is None:
            return {
                "name": self.name, "z": [float(v) for v in self.z], "feasible": False, "reason": self.out_of_range,
                "joint_limit_hit": None, "peak_joint_speed_rad_s": None, "max_tracking_error_m": None,
                "regrasp_needed": True, "regrasp_why": [str(self.out_of_range)], "min_limit_margin": None,
            }  # fmt: skip
        margin = None if self.execution is None else self.execution.run.min_limit_margin
        return {"name": self.name, **self.verdict.as_dict(), "min_limit_margin": margin}


def with_duration(problem: GraspProblem, duration_s: float) -> GraspProblem:
    """The same stitch executed over ``duration_s`` (the path and H unchanged; the joint speeds scale)."""
    stitch = dataclasses.replace(problem.stitch, duration_s=float(duration_s))
    return dataclasses.replace(problem, stitch=stitch, cost=problem.cost.with_stitch(stitch))


def comparison_grasps(
    problem: GraspProblem, z_star: ArrayLike, z_hand: ArrayLike | None = None
) -> list[tuple[str, Array]]:
    """(name, z) of the grasps compared (see the module docstring), z* last."""
    m = problem.manifold
    grasps = [
        ("paper_z0", np.array([0.0, 0.0])),
        ("surgeon_rule", np.array([SURGEON_RULE_N, SURGEON_RULE_ALPHA_RAD])),
        ("mid_needle", np.array([0.5, 0.0])),
    ]
    if m.n_min > 0.0 or m.n_max < 1.0:
        grasps += [("range_swage_end", np.array([m.n_min, 0.0])), ("range_point_end", np.array([m.n_max, 0.0]))]
    if z_hand is not None:
        grasps.append(("unguided_hand", np.asarray(z_hand, dtype=float)))
    grasps.append(("optimum", np.asarray(z_star, dtype=float)))
    return grasps


def compare_grasps(problem: GraspProblem, grasps: Sequence[tuple[str, Array]]) -> list[Comparison]:
    out = []
    for name, z in grasps:
        outside = problem.manifold.range_reason(float(z[0]))
        if outside is not None:
            out.append(Comparison(name, z, None, None, outside))
            continue
        verdict, execution = execute_and_judge(problem, z)
        out.append(Comparison(name, z, verdict, execution))
    return out


def _worst(comparisons: Sequence[Comparison]) -> Comparison | None:
    """Of the executed grasps other than z*: the one that strays furthest from the path among those needing a
    re-grasp; when none needs one, the one closest to a joint limit."""
    executed = [c for c in comparisons[:-1] if c.verdict is not None and c.execution is not None]
    needing = [c for c in executed if c.verdict is not None and c.verdict.needed]
    if needing:
        return max(needing, key=lambda c: c.verdict.max_tracking_error_m or 0.0)  # type: ignore[union-attr]
    return min(executed, key=lambda c: c.execution.run.min_limit_margin) if executed else None  # type: ignore[union-attr]


def summary_text(scenario: str, duration_s: float, comparisons: Sequence[Comparison]) -> str:
    """Which grasps need a re-grasp on this stitch, and whether z* does, in plain words."""
    optimum = comparisons[-1]
    others = [c for c in comparisons[:-1] if c.verdict is not None]
    needing = [c for c in others if c.verdict is not None and c.verdict.needed]
    head = f"{scenario}, stitch over {duration_s:g} s: "
    assert optimum.verdict is not None
    if optimum.verdict.needed:
        text = f"z* = {np.round(optimum.z, 3).tolist()} itself needs a re-grasp ({'; '.join(optimum.verdict.why)})"
        if needing:
            text += f"; so do {', '.join(c.name for c in needing)}"
        return head + text + ". No grasp compared here has a re-grasp that z* avoids."
    if needing:
        listed = "; ".join(f"{c.name} {np.round(c.z, 3).tolist()} ({c.verdict.why[0]})" for c in needing)  # type: ignore[union-attr]
        return head + f"z* needs no re-grasp, but {listed}."
    assert optimum.execution is not None
    margins = [c.execution.run.min_limit_margin for c in others if c.execution is not None]
    return head + (
        f"no grasp compared needs a re-grasp, z* included; z*'s smallest joint-limit margin is "
        f"{optimum.execution.run.min_limit_margin:.3f} of the range (the others' {min(margins):.3f} to "
        f"{max(margins):.3f}), its peak joint speed {optimum.verdict.peak_joint_speed_rad_s:.2f} rad/s."
    )


def _verdict_words(comp: Comparison) -> str:
    """The verdict in a few words, for a figure's title."""
    v = comp.verdict
    if v is None or not v.needed:
        return "no re-grasp needed" if v is not None else "outside the usable range"
    words = [] if v.feasible else ["infeasible"]
    if v.joint_limit_hit:
        words.append("joint clipped")
    if v.speed_limit_exceeded_joint is not None:
        words.append(f"joint {v.speed_limit_exceeded_joint} too fast")
    if v.max_tracking_error_m is not None and any(w.startswith("the needle leaves") for w in v.why):
        words.append(f"{v.max_tracking_error_m * 1e3:.1f} mm off the path")
    return "re-grasp needed: " + ", ".join(words)  # the rules: app.sim.regrasp


def _plots(problem: GraspProblem, comparisons: Sequence[Comparison], directory: Path, prefix: str) -> list[str]:
    from app.reports.plots import plot_execution, plot_paths  # matplotlib only when plotting

    paths: list[str] = []
    worst = _worst(comparisons)
    for label, comp in (("worst", worst), ("optimum", comparisons[-1])):
        if comp is None or comp.execution is None:
            continue
        title = (
            f"{_verdict_words(comp)}\n{problem.scenario.name}, {problem.stitch.duration_s:g} s, {comp.name} "
            f"{np.round(comp.z, 3).tolist()}"
        )
        run = comp.execution.run
        paths += [str(p) for p in plot_execution(run, directory, f"{prefix}_{label}", title)]
        path_png = directory / f"{prefix}_{label}_path.png"
        paths.append(str(plot_paths(run, problem.stitch.T_world_base, path_png, f"{title}: tip path")))
    return paths


def comparison_block(
    problem: GraspProblem,
    z_star: ArrayLike,
    *,
    z_hand: ArrayLike | None = None,
    plots_dir: Path | None = None,
    prefix: str = "comparison",
) -> dict[str, Any]:
    """The comparison on one problem: rows, the worst one's name, the plain-words summary and the figures
    (like the paper's Fig. 8) of the worst comparison and of z*."""
    comparisons = compare_grasps(problem, comparison_grasps(problem, z_star, z_hand))
    worst = _worst(comparisons)
    return {
        "scenario": problem.scenario.name,
        "duration_s": problem.stitch.duration_s,
        "comparisons": [c.row() for c in comparisons],
        "worst": None if worst is None else worst.name,
        "summary": summary_text(problem.scenario.name, problem.stitch.duration_s, comparisons),
        "plots": [] if plots_dir is None else _plots(problem, comparisons, plots_dir, prefix),
    }
