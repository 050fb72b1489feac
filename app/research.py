"""A researcher's way in: scenarios, the cost H(z), the optimiser, cost maps and stitches as plain Python.

Nothing here starts a service or opens a bus; it needs only the modules below it (grasp, optimiser, sim,
and matplotlib for :func:`costmap_png`)::

    import app.research as ng

    problem = ng.load("sh26-port")           # a preset, or a scenario YAML file of one's own
    best = ng.optimise(problem)              # projected gradient descent from the scenario's z0
    print(best.z, best.H, best.iterations)   # z* = [n, alpha]
    print(ng.cost(problem, best.z, grad=True))
    run = ng.run_stitch(problem, best.z)     # the PSM executing the stitch from that grasp (CLIK)
    print(run.q.shape, run.figures.min_limit_margin)

A grasp is z = [n, alpha]: n in [0, 1] along the needle from its tail to its tip, alpha [rad] the angle of the
approach about the needle (Selvaggio et al., IROS 2019, eq. 5). H(z) is the joint-limit term plus the
task-oriented manipulability along the stitch (eqs. 8-10), +inf where the stitch cannot be followed.
docs/grasp-optimiser.md has the conventions and the departures from the paper.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from numpy.typing import ArrayLike

from app.grasp.cost import Branch
from app.grasp.problem import GraspProblem
from app.kinematics.se3 import Array
from app.models.descriptions import NeedleDescription, ScenarioDescription
from app.models.registry import list_scenarios, load_scenario, load_scenario_file, robots_dir
from app.optimiser import CostMap, DescentResult, GlobalResult, compute_cost_map, global_optimise
from app.optimiser import projected_gradient_descent as _descent
from app.sim.stitch_execution import StitchFigures, execute_grasp, stitch_figures

__all__ = [
    "Cost",
    "CostMap",
    "DescentResult",
    "GlobalResult",
    "GraspProblem",
    "NeedleDescription",
    "StitchRun",
    "cost",
    "costmap",
    "costmap_png",
    "load",
    "needle",
    "optimise",
    "optimise_global",
    "run_stitch",
    "scenarios",
]


def scenarios() -> list[str]:
    """The names of the preset scenarios (``robots/scenarios/*.yaml``)."""
    return [scenario.name for scenario in list_scenarios()]


def needle(*, arc_deg: float, radius_m: float | None = None, arc_length_m: float | None = None) -> NeedleDescription:
    """A circular-arc needle of one's own: its arc [deg] and either its radius or its arc length [m]."""
    return NeedleDescription(name="custom", arc_deg=arc_deg, radius_m=radius_m, arc_length_m=arc_length_m)


def load(scenario: str | Path, *, needle: NeedleDescription | None = None, samples: int | None = None) -> GraspProblem:
    """The grasp problem of a preset scenario (by name) or of a scenario YAML file (a path).

    A file's ``stitch.trajectory_file`` is read relative to that file. ``needle`` replaces the scenario's
    named needle; ``samples`` the number N of stitch samples. Bad files raise the typed errors of
    :mod:`app.models` (a :class:`pydantic.ValidationError` names the field).
    """
    path = Path(scenario)
    if not (isinstance(scenario, Path) or path.suffix in (".yaml", ".yml")):
        description, base_dir = load_scenario(str(scenario)), robots_dir() / "scenarios"
    elif needle is None:  # its needle must then be one of robots/needles.yaml
        description, base_dir = load_scenario_file(path), path.resolve().parent
    else:  # its own needle: the file's needle name is not looked up
        text = path.read_text(encoding="utf-8")
        description, base_dir = ScenarioDescription.model_validate(yaml.safe_load(text)), path.resolve().parent
    return GraspProblem.from_scenario(description, samples=samples, base_dir=base_dir, needle=needle)


@dataclass(frozen=True)
class Cost:
    """H(z) of one grasp; ``branch`` is the IK branch the robot would follow, ``reason`` why it is infeasible."""

    z: Array
    H: float  # +inf where infeasible
    feasible: bool
    grad: Array | None  # dH/dz, with grad=True
    branch: Branch | None
    reason: str | None


def cost(problem: GraspProblem, z: ArrayLike, *, grad: bool = False) -> Cost:
    """The cost of the grasp ``z`` = [n, alpha] (and its exact gradient)."""
    batch = problem.cost.evaluate(np.asarray(z, dtype=float).reshape(1, 2), grad=grad)
    return Cost(
        z=batch.z[0].copy(),
        H=float(batch.H[0]),
        feasible=bool(batch.feasible[0]),
        grad=None if batch.grad is None else batch.grad[0].copy(),
        branch=batch.branch(0),
        reason=batch.reason(0),
    )


def optimise(problem: GraspProblem, z0: ArrayLike | None = None) -> DescentResult:
    """z* by projected gradient descent (eq. 13) from ``z0`` (default: the scenario's), with its history."""
    return _descent(problem.cost, problem.z0 if z0 is None else np.asarray(z0, dtype=float))


def optimise_global(problem: GraspProblem, *, grid: int = 24) -> GlobalResult:
    """Every local minimum, ranked, by descents seeded from the minima of a ``grid`` x ``grid`` cost map."""
    return global_optimise(problem.cost, grid=grid)


def costmap(problem: GraspProblem, grid: int = 32) -> CostMap:
    """H over a ``grid`` x ``grid`` map of n x alpha over the whole needle: ``H[i, j]`` at ``n[i]``,
    ``alpha[j]`` (+inf where infeasible or where n lies outside the needle's usable grasp range)."""
    return compute_cost_map(problem.cost, grid)


def costmap_png(cmap: CostMap, path: str | Path, *, title: str = "H(z)") -> Path:
    """The map as a PNG image (matplotlib), its best cell marked; the path written."""
    from app.reports.plots import plot_cost_map

    best = cmap.best_cell()
    marks: dict[str, Sequence[float]] | None = (
        {"best cell": [float(cmap.n[best[0]]), float(cmap.alpha[best[1]])]} if best else None
    )
    return plot_cost_map(cmap.n, cmap.alpha, cmap.H, Path(path), title, marks)


@dataclass(frozen=True)
class StitchRun:
    """The PSM executing the stitch after grasping at ``z``: joints over time and the figures of the records."""

    z: Array
    planned_feasible: bool  # the planned joint path stays inside the limits (H(z) finite)
    t_s: Array  # (T,) [s]
    q: Array  # (T, 6) joints [rad, rad, m, rad, rad, rad]
    qdot: Array  # (T, 6) joint speeds after saturation [rad/s, rad/s, m/s, rad/s, rad/s, rad/s]
    tracking_error_m: Array  # (T,) the tool's distance from the planned path [m]
    figures: StitchFigures  # limit contact, least limit margin, peak joint speed, a resampled trace


def run_stitch(problem: GraspProblem, z: ArrayLike) -> StitchRun:
    """Grasp at ``z`` and run the stitch with CLIK and the joints' saturation (the simulated dVRK's PSM)."""
    execution = execute_grasp(problem, z)
    run = execution.run
    return StitchRun(
        z=np.asarray(execution.plan.z, dtype=float),
        planned_feasible=bool(execution.plan.feasible),
        t_s=run.t_s,
        q=run.q,
        qdot=run.qdot,
        tracking_error_m=run.error_m,
        figures=stitch_figures(run),
    )
