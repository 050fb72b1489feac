"""Warm restart: re-optimise from the last optimum when the stitch (or the needle) moves a little.

This is what keeps guidance live while the needle is tracked: a small move changes z* a little, and
a few descent steps from the previous z* find it again. If the previous optimum has become
infeasible, a global search takes over.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from app.grasp.cost import GraspCost
from app.grasp.stitch import Stitch
from app.kinematics.se3 import Array
from app.optimiser.descent import DescentOptions, DescentResult, projected_gradient_descent
from app.optimiser.global_search import global_optimise

__all__ = ["WarmOptimiser", "WarmUpdate"]


@dataclass(frozen=True)
class WarmUpdate:
    result: DescentResult
    warm: bool  # False when the global search had to run


class WarmOptimiser:
    """Holds the current cost and optimum; :meth:`update` follows stitch changes."""

    def __init__(self, cost: GraspCost, z0: ArrayLike | None = None, options: DescentOptions | None = None) -> None:
        self.cost = cost
        self.options = options
        self.z_opt: Array | None = None
        first = self._solve(np.asarray(z0, dtype=float) if z0 is not None else None)
        self.last = first

    def _solve(self, start: Array | None) -> WarmUpdate:
        if start is not None:
            res = projected_gradient_descent(self.cost, start, self.options)
            if np.isfinite(res.H):
                self.z_opt = res.z
                return WarmUpdate(res, warm=True)
        best = global_optimise(self.cost, options=self.options).best
        if best is None:
            res = projected_gradient_descent(
                self.cost, self.cost.manifold.clip(start if start is not None else [0.0, 0.0])
            )
            self.z_opt = None
            return WarmUpdate(res, warm=False)
        self.z_opt = best.descent.z
        return WarmUpdate(best.descent, warm=False)

    def update(self, stitch: Stitch) -> WarmUpdate:
        self.cost = self.cost.with_stitch(stitch)
        self.last = self._solve(self.z_opt)
        return self.last
