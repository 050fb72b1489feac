"""Optimisation on the grasp manifold: projected descent (eq. 13), global search, warm restart,
cost map.

Owns: the search for z*. Imports grasp (and below); must not import control, sim or I/O libraries.
"""

from app.optimiser.costmap import CostMap, compute_cost_map
from app.optimiser.descent import DescentOptions, DescentResult, projected_gradient_descent
from app.optimiser.global_search import GlobalResult, LocalMinimum, global_optimise
from app.optimiser.warm import WarmOptimiser, WarmUpdate

__all__ = [
    "CostMap",
    "DescentOptions",
    "DescentResult",
    "GlobalResult",
    "LocalMinimum",
    "WarmOptimiser",
    "WarmUpdate",
    "compute_cost_map",
    "global_optimise",
    "projected_gradient_descent",
]
