"""The ways of choosing a grasp that the study scores, each a function of the problem.

* ``surgeon_rule``: the rule of thumb of :func:`app.grasp.rules.surgeon_rule_grasp` (no planning).
* ``hand``: the grasp nearest to the pose the tool arrives in without guidance (no planning). Model: the
  surgeon brings the tip to the point the rule of thumb names, but the instrument keeps the orientation it
  has coming down the port, its wrist straight and its roll at zero (q4 = q5 = q6 = 0 on the shaft
  direction that reaches that point); the grasp taken is that pose projected onto the needle
  (:meth:`app.grasp.manifold.GraspManifold.project`, jaw symmetry included), moved into the usable range.
* ``grid32`` / ``grid64``: the lowest H of a K x K grid spanning the usable range and alpha's box (the
  brute-force peer, as CWRU's offline grasp enumeration).
* ``local``: projected gradient descent (eqs. 12-13) from ``surgeon_rule``.
* ``global``: :func:`app.optimiser.global_search.global_optimise` with its defaults.

Each returns a :class:`Choice`: the grasp, its H (+inf if infeasible) and the planning time (None for
the two that do not plan).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from app.grasp.problem import GraspProblem
from app.grasp.rules import surgeon_rule_grasp
from app.kinematics.se3 import Array, transform_inverse
from app.optimiser.descent import projected_gradient_descent
from app.optimiser.global_search import global_optimise

__all__ = ["GRID_SIZES", "STRATEGIES", "Choice", "GridScan", "choose", "grid_scan", "hand_grasp"]

GRID_SIZES = (32, 64)  # the brute-force grids, K x K


@dataclass(frozen=True)
class Choice:
    strategy: str
    z: Array  # (2,)
    H: float
    planning_time_s: float | None


@dataclass(frozen=True)
class GridScan:
    """H over a K x K grid of the usable range: ``z`` (K*K, 2), ``H`` (K*K,)."""

    z: Array
    H: Array
    wall_time_s: float

    def best(self) -> tuple[Array, float]:
        if not np.any(np.isfinite(self.H)):
            return self.z[0].copy(), float("inf")
        g = int(np.argmin(self.H))
        return self.z[g].copy(), float(self.H[g])


def grid_scan(problem: GraspProblem, k: int) -> GridScan:
    start = time.perf_counter()
    m = problem.manifold
    n = np.linspace(m.n_min, m.n_max, k)
    alpha = np.linspace(m.alpha_min, m.alpha_max, k)
    z = np.stack(np.meshgrid(n, alpha, indexing="ij"), axis=-1).reshape(-1, 2)
    H = problem.cost.evaluate(z).H.copy()
    return GridScan(z, H, time.perf_counter() - start)


def hand_grasp(problem: GraspProblem) -> Array:
    """The unguided hand's grasp (see the module docstring)."""
    m = problem.manifold
    z_rule = surgeon_rule_grasp(m)
    T_base_needle = problem.stitch.T_base_needle_at(0.0)
    T_target = T_base_needle @ m.T_needle_tip(z_rule)
    q = np.asarray(problem.kin.ik(T_target).q, dtype=float).copy()
    if not np.all(np.isfinite(q[:3])):
        return z_rule  # the rule's point is out of reach: the hand holds where it aimed
    q[3:] = 0.0
    T_arrive = problem.kin.fk(q)
    T_arrive[:3, 3] = T_target[:3, 3]
    projection = m.project(transform_inverse(T_base_needle) @ T_arrive)
    return m.clip(projection.z)


def _fixed(name: str, z: Array, problem: GraspProblem) -> Choice:
    return Choice(name, z, problem.cost.value(z), None)


def _surgeon(problem: GraspProblem, scans: dict[int, GridScan]) -> Choice:
    return _fixed("surgeon_rule", surgeon_rule_grasp(problem.manifold), problem)


def _hand(problem: GraspProblem, scans: dict[int, GridScan]) -> Choice:
    return _fixed("hand", hand_grasp(problem), problem)


def _grid(k: int) -> Callable[[GraspProblem, dict[int, GridScan]], Choice]:
    def run(problem: GraspProblem, scans: dict[int, GridScan]) -> Choice:
        scan = scans[k] if k in scans else grid_scan(problem, k)
        scans[k] = scan
        z, H = scan.best()
        return Choice(f"grid{k}", z, H, scan.wall_time_s)

    return run


def _local(problem: GraspProblem, scans: dict[int, GridScan]) -> Choice:
    start = time.perf_counter()
    res = projected_gradient_descent(problem.cost, surgeon_rule_grasp(problem.manifold))
    return Choice("local", np.asarray(res.z, dtype=float), float(res.H), time.perf_counter() - start)


def _global(problem: GraspProblem, scans: dict[int, GridScan]) -> Choice:
    start = time.perf_counter()
    best = global_optimise(problem.cost).best
    elapsed = time.perf_counter() - start
    if best is None:
        return Choice("global", surgeon_rule_grasp(problem.manifold), float("inf"), elapsed)
    return Choice("global", np.asarray(best.z, dtype=float), float(best.H), elapsed)


STRATEGIES: dict[str, Callable[[GraspProblem, dict[int, GridScan]], Choice]] = {
    "surgeon_rule": _surgeon,
    "hand": _hand,
    **{f"grid{k}": _grid(k) for k in GRID_SIZES},
    "local": _local,
    "global": _global,
}


def choose(problem: GraspProblem, scans: dict[int, GridScan] | None = None) -> list[Choice]:
    """Every strategy's grasp on this problem; ``scans`` collects the grid scans made (the oracle reuses the
    64 x 64 one)."""
    scans = {} if scans is None else scans
    return [strategy(problem, scans) for strategy in STRATEGIES.values()]
