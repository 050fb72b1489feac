"""Global search over the whole grasp manifold: the paper's descent finds a local minimum only.

A coarse cost map locates every basin (cells no higher than their feasible 8-neighbours); each is
refined by projected gradient descent; minima closer than ``merge_distance`` (in normalised z)
are merged. The result ranks every distinct local minimum, so the surgeon can choose a trade-off.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from app.grasp.cost import GraspCost
from app.optimiser.costmap import CostMap, compute_cost_map
from app.optimiser.descent import DescentOptions, DescentResult, projected_gradient_descent

__all__ = ["GlobalResult", "LocalMinimum", "global_optimise"]


@dataclass(frozen=True)
class LocalMinimum:
    z: list[float]
    H: float
    branch: dict[str, object] | None
    descent: DescentResult


@dataclass(frozen=True)
class GlobalResult:
    minima: list[LocalMinimum]  # ranked, best first
    cost_map: CostMap
    wall_time_s: float

    @property
    def best(self) -> LocalMinimum | None:
        return self.minima[0] if self.minima else None


def _seed_cells(cmap: CostMap, max_seeds: int) -> list[tuple[int, int]]:
    H = cmap.H
    padded = np.pad(H, 1, constant_values=np.inf)
    k_n, k_a = H.shape
    neighbours = np.stack(
        [
            padded[1 + di : 1 + di + k_n, 1 + dj : 1 + dj + k_a]
            for di in (-1, 0, 1)
            for dj in (-1, 0, 1)
            if (di, dj) != (0, 0)
        ]
    )
    is_min = np.isfinite(H) & np.all(neighbours >= H, axis=0)
    cells = [(int(i), int(j)) for i, j in zip(*np.nonzero(is_min), strict=True)]
    cells.sort(key=lambda c: H[c])
    return cells[:max_seeds]


def global_optimise(
    cost: GraspCost,
    *,
    grid: int = 24,
    max_seeds: int = 8,
    merge_distance: float = 2e-2,
    options: DescentOptions | None = None,
) -> GlobalResult:
    start = time.perf_counter()
    cmap = compute_cost_map(cost, grid)
    span = cost.manifold.upper - cost.manifold.lower
    minima: list[LocalMinimum] = []
    for i, j in _seed_cells(cmap, max_seeds):
        res = projected_gradient_descent(cost, [cmap.n[i], cmap.alpha[j]], options)
        if not np.isfinite(res.H):
            continue
        if any(np.linalg.norm((np.array(m.z) - res.z) / span) < merge_distance for m in minima):
            continue
        minima.append(LocalMinimum(res.z.tolist(), res.H, res.branch.as_dict() if res.branch else None, res))
    minima.sort(key=lambda m: m.H)
    return GlobalResult(minima, cmap, time.perf_counter() - start)
