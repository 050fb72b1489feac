"""Outcomes of one stitch: each strategy's grasp executed with CLIK and judged by
:func:`app.sim.regrasp.execute_and_judge`, and the oracle.

The oracle says whether any grasp of the 64 x 64 grid over the usable range avoids a re-grasp. It executes
only what it must: infeasible cells need a re-grasp by definition (no execution); the feasible ones are
tried in order of H, a cell whose planned joint path already needs a revolute joint faster than
:data:`PLAN_SPEED_REJECT_RATIO` times the dVRK maximum is rejected on the plan alone (CLIK tracks that plan,
its feed-forward term is the planned speed), and execution stops at the first cell that passes, or after
:data:`ORACLE_MAX_EXECUTIONS` executions (the stitch's oracle is then "undecided", counted apart).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from app.grasp.problem import GraspProblem
from app.models.descriptions import ScenarioDescription
from app.sim.regrasp import RegraspVerdict, execute_and_judge
from app.sim.stitch_execution import DVRK_PSM_MAX_JOINT_SPEED
from app.study.strategies import Choice, GridScan, choose, grid_scan

__all__ = [
    "ORACLE_GRID", "ORACLE_MAX_EXECUTIONS", "PLAN_SPEED_REJECT_RATIO", "StitchOutcome", "oracle", "run_stitch",
]  # fmt: skip

ORACLE_GRID = 64
ORACLE_MAX_EXECUTIONS = 24  # CLIK runs the oracle may spend on one stitch before calling it undecided
PLAN_SPEED_REJECT_RATIO = 1.25  # planned peak speed / dVRK maximum beyond which a cell is rejected unexecuted


@dataclass
class StitchOutcome:
    index: int
    scenario: str
    needle: str
    rows: list[dict[str, Any]] = field(default_factory=list)
    oracle: dict[str, Any] = field(default_factory=dict)
    wall_time_s: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        return {
            "index": self.index, "scenario": self.scenario, "needle": self.needle, "rows": self.rows,
            "oracle": self.oracle, "wall_time_s": self.wall_time_s,
        }  # fmt: skip


Judged = tuple[RegraspVerdict | None, float | None, str | None]


def _judge(problem: GraspProblem, z: np.ndarray, H: float) -> Judged:
    """(verdict, min limit margin, None); for an infeasible grasp (a re-grasp without execution) (None, None,
    why the plan is infeasible)."""
    if not math.isfinite(H):
        return None, None, f"infeasible: {problem.cost.evaluate(z).reason(0)}"
    verdict, execution = execute_and_judge(problem, z)
    return verdict, None if execution is None else float(execution.run.min_limit_margin), None


def _row(choice: Choice, verdict: RegraspVerdict | None, margin: float | None, reason: str | None) -> dict[str, Any]:
    needed = True if verdict is None else verdict.needed
    return {
        "strategy": choice.strategy,
        "z": [float(v) for v in choice.z],
        "H": choice.H if math.isfinite(choice.H) else None,
        "regrasp_needed": needed,
        "why": [str(reason)] if verdict is None else list(verdict.why),
        "peak_joint_speed_rad_s": None if verdict is None else verdict.peak_joint_speed_rad_s,
        "min_limit_margin": margin,
        "planning_time_s": choice.planning_time_s,
    }


def _planned_speed_ratio(problem: GraspProblem, z: np.ndarray) -> float:
    """Peak over the plan of |dq/dt| / dVRK maximum (revolute joints), the stitch on its min-jerk time law."""
    plan = problem.cost.trajectory(z)
    s = problem.stitch.s
    dq_ds = np.diff(plan.q, axis=0) / np.diff(s)[:, None]
    s_mid = 0.5 * (s[1:] + s[:-1])
    tau = np.interp(s_mid, *_MIN_JERK_TABLE)  # tau = t / T at that s
    ds_dt = 30.0 * tau**2 * (1.0 - tau) ** 2 / problem.stitch.duration_s
    speed = np.abs(dq_ds) * ds_dt[:, None]
    ratio = np.where(problem.limits.revolute, speed / DVRK_PSM_MAX_JOINT_SPEED, 0.0)
    return float(np.max(ratio)) if np.all(np.isfinite(ratio)) else math.inf


_TAU = np.linspace(0.0, 1.0, 2001)
_MIN_JERK_TABLE = (10 * _TAU**3 - 15 * _TAU**4 + 6 * _TAU**5, _TAU)  # s(tau), tau: to invert s by interpolation


def oracle(problem: GraspProblem, scan: GridScan, known: dict[tuple[float, float], bool]) -> dict[str, Any]:
    """Does any cell of ``scan`` avoid a re-grasp? ``known``: verdicts already made on this stitch, by z."""
    order = [int(g) for g in np.argsort(scan.H) if math.isfinite(scan.H[g])]
    executed = rejected = 0
    for g in order:
        z = scan.z[g]
        key = (float(z[0]), float(z[1]))
        if key in known:
            if not known[key]:
                return {"solvable": True, "z": list(key), "executions": executed, "plan_rejected": rejected}
            continue
        if executed >= ORACLE_MAX_EXECUTIONS:
            return {"solvable": None, "z": None, "executions": executed, "plan_rejected": rejected}
        if _planned_speed_ratio(problem, z) > PLAN_SPEED_REJECT_RATIO:
            rejected += 1
            continue
        verdict, _ = execute_and_judge(problem, z)
        executed += 1
        if not verdict.needed:
            return {"solvable": True, "z": list(key), "executions": executed, "plan_rejected": rejected}
    return {"solvable": False, "z": None, "executions": executed, "plan_rejected": rejected}


def run_stitch(index: int, scenario: ScenarioDescription) -> StitchOutcome:
    """Every strategy and the oracle on one stitch."""
    start = time.perf_counter()
    problem = GraspProblem.from_scenario(scenario)
    scans: dict[int, GridScan] = {}
    out = StitchOutcome(index, scenario.name, scenario.needle)
    judged: dict[tuple[float, float], Judged] = {}
    for choice in choose(problem, scans):
        key = (float(choice.z[0]), float(choice.z[1]))
        if key not in judged:  # two strategies on the same grasp share one execution
            judged[key] = _judge(problem, choice.z, choice.H)
        out.rows.append(_row(choice, *judged[key]))
    known = {key: verdict is None or verdict.needed for key, (verdict, _, _) in judged.items()}
    scan = scans.get(ORACLE_GRID) or grid_scan(problem, ORACLE_GRID)
    out.oracle = oracle(problem, scan, known)
    out.wall_time_s = time.perf_counter() - start
    return out
