"""What decides z* = [n*, alpha*]: the global optimum of every preset scenario under variations of the
grasp model, printed as one JSON object (the figures of docs/results/grasp-optimum.md).

Variations: the task length L of x_hat (the paper's plain vector, L = needle radius); the grasp distance
d along the jaws (the paper's hinge d = 0, the instrument's mid-jaw 5 mm, the jaw end 10 mm); the usable
range (the needle's, the whole needle); the stitch turned by +-10 deg about the RCM's x or z axis (the
same as turning the RCM the other way: z is the shaft at zero joints, x tilts the port). For each, the
wrist-yaw q6 along the stitch at z* (alpha only turns q6 when d = 0, so then alpha* centres q6 in its
range) and, at n*, how far q1..q5 move for a 1 rad change of alpha.

Usage: python tools/grasp_study.py [--grid 24]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.grasp import GraspProblem  # noqa: E402
from app.models.registry import list_scenarios  # noqa: E402
from app.optimiser.global_search import global_optimise  # noqa: E402

D_VALUES_M = (0.0, 0.005, 0.010)


def _optimum(problem: GraspProblem, grid: int) -> dict[str, Any]:
    best = global_optimise(problem.cost, grid=grid).best
    if best is None:
        return {"z": None}
    z = np.array(best.z)
    q = problem.cost.trajectory(z).q
    lo, hi = problem.limits.lower[5], problem.limits.upper[5]
    a_lo, a_hi = problem.manifold.alpha_min, problem.manifold.alpha_max
    q_a = problem.cost.trajectory([z[0], max(a_lo, z[1] - 0.5)]).q
    q_b = problem.cost.trajectory([z[0], min(a_hi, z[1] + 0.5)]).q
    dq = np.nanmax(np.abs(q_b - q_a), axis=0)
    return {
        "z": [round(float(v), 4) for v in z],
        "H": round(float(best.H), 4),
        "q6_deg_min_mean_max": [round(float(np.degrees(f(q[:, 5]))), 1) for f in (np.min, np.mean, np.max)],
        "q6_limits_deg": [round(float(np.degrees(lo)), 1), round(float(np.degrees(hi)), 1)],
        "dq_per_rad_alpha_deg_q1245": [round(float(np.degrees(dq[j])), 2) for j in (0, 1, 3, 4)],
        "dq_per_rad_alpha_mm_q3": round(float(dq[2] * 1e3), 2),
    }


def _variant(
    problem: GraspProblem, *, d: float | None = None, whole: bool = False, turn_deg: float = 0.0, axis: int = 2
) -> Any:
    m = problem.manifold
    m = dataclasses.replace(
        m,
        grasp_distance_m=m.grasp_distance_m if d is None else d,
        n_min=0.0 if whole else m.n_min,
        n_max=1.0 if whole else m.n_max,
    )
    stitch = problem.stitch
    if turn_deg:
        c, s = np.cos(np.radians(turn_deg)), np.sin(np.radians(turn_deg))
        i, j = [k for k in range(3) if k != axis]
        R = np.eye(4)
        R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
        stitch = stitch.moved(stitch.T_world_base @ R @ np.linalg.inv(stitch.T_world_base))
    cost = type(problem.cost)(
        problem.kin, problem.limits, m, stitch, joint_limit_lambda=1.0 / problem.cost.inv_lambda,
        manipulability_weight=problem.cost.w_manip, task_length_m=problem.cost.task_length_m,
    )  # fmt: skip
    return dataclasses.replace(problem, manifold=m, stitch=stitch, cost=cost)


def study(grid: int) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for scenario in list_scenarios():
        base = GraspProblem.from_name(scenario.name)
        row: dict[str, Any] = {
            "grasp_distance_m": base.manifold.grasp_distance_m,
            "usable_n": [base.manifold.n_min, base.manifold.n_max],
            "default": _optimum(base, grid),
            "task_length_needle_radius": _optimum(base.with_task_length("needle_radius"), grid),
            "whole_needle": _optimum(_variant(base, whole=True), grid),
        }
        for d in D_VALUES_M:
            row[f"d_{d * 1e3:g}mm_whole_needle"] = _optimum(_variant(base, d=d, whole=True), grid)
        for axis, name in ((0, "x"), (2, "z")):
            for turn in (-10.0, 10.0):
                row[f"stitch_turned_{turn:+g}deg_about_rcm_{name}"] = _optimum(
                    _variant(base, turn_deg=turn, axis=axis), grid
                )
        out[scenario.name] = row
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grid", type=int, default=24)
    args = parser.parse_args()
    print(json.dumps(study(args.grid)))


if __name__ == "__main__":
    main()
