"""H over an n x alpha grid with a feasibility mask and, for each infeasible cell, the reason.

The grid spans the whole needle, n in [0, 1], so a map shows where the usable range (the box of
eq. 12) ends: cells outside it are +inf, ``in_range`` False, and their reason says so."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from app.grasp.cost import CostBatch, GraspCost
from app.kinematics.se3 import Array

__all__ = ["CostMap", "compute_cost_map"]


@dataclass(frozen=True)
class CostMap:
    """``H[i, j]`` is the cost at (n[i], alpha[j]); +inf where infeasible."""

    n: Array  # (K_n,)
    alpha: Array  # (K_a,)
    H: Array  # (K_n, K_a)
    batch: CostBatch
    wall_time_s: float
    range_reasons: tuple[str | None, ...] = ()  # per n[i]: why it is outside the usable range (None inside)

    @property
    def feasible(self) -> Array:
        return np.isfinite(self.H)

    @property
    def in_range(self) -> Array:
        """(K_n, K_a) bool: the cell lies in the usable range (the box of eq. 12)."""
        inside = np.array([r is None for r in self.range_reasons] or [True] * len(self.n))
        return np.repeat(inside[:, None], len(self.alpha), axis=1)

    def reason(self, i: int, j: int) -> str | None:
        if self.range_reasons and self.range_reasons[i] is not None:
            return self.range_reasons[i]
        return self.batch.reason(i * len(self.alpha) + j)

    def reasons(self) -> list[list[str | None]]:
        return [[self.reason(i, j) for j in range(len(self.alpha))] for i in range(len(self.n))]

    def best_cell(self) -> tuple[int, int] | None:
        if not np.any(self.feasible):
            return None
        i, j = np.unravel_index(int(np.argmin(self.H)), self.H.shape)
        return int(i), int(j)


def compute_cost_map(cost: GraspCost, grid: int | tuple[int, int] = 32) -> CostMap:
    k_n, k_a = (grid, grid) if isinstance(grid, int) else grid
    if k_n < 2 or k_a < 2:
        raise ValueError("a cost map needs at least 2 x 2 cells")
    start = time.perf_counter()
    m = cost.manifold
    n = np.linspace(0.0, 1.0, k_n)
    alpha = np.linspace(m.alpha_min, m.alpha_max, k_a)
    z = np.stack(np.meshgrid(n, alpha, indexing="ij"), axis=-1).reshape(-1, 2)
    batch = cost.evaluate(z, whole_needle=True)
    range_reasons = tuple(m.range_reason(float(v)) for v in n)
    H = batch.H.reshape(k_n, k_a).copy()
    H[[r is not None for r in range_reasons]] = np.inf
    return CostMap(n, alpha, H, batch, time.perf_counter() - start, range_reasons)
