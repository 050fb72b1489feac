"""The cost map drawn on the needle: each grasp (n, alpha) as a coloured cell where the tool would be.

A cell sits at the grasp point p(n) moved back along the tool's approach axis: p(n) - d z_tip(n, alpha),
with z_tip from :meth:`~app.grasp.manifold.GraspManifold.T_needle_held` (the point the jaws hold).
Over alpha in [alpha-, alpha+] that is a half-ring of radius d around the wire, so the band reads as
"come in from here": the colour at a spot of the ring is the cost of approaching the needle from that
side at that point. Cells outside the needle's usable grasp range (``usable_n`` of the manifold, the box
of eq. 12) are marked ``in_range`` False: the painter draws them apart, as out of range.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from app.dashboard.colors import CostGrid, CostScale, cost_array
from app.grasp.manifold import GraspManifold
from app.kinematics.se3 import Array

__all__ = ["BAND_OFFSET_M", "CostBand", "cost_band"]

BAND_OFFSET_M = 0.0025  # [m] band radius around the needle wire (display only)


@dataclass(frozen=True)
class CostBand:
    points_world: Array  # (K_n, K_a, 3) cell centres
    colors: Array  # (K_n, K_a, 3) uint8
    feasible: Array  # (K_n, K_a) bool; False cells are drawn in INFEASIBLE_RGB
    scale: CostScale
    in_range: Array  # (K_n, K_a) bool; False: outside the usable grasp range (drawn as out of range)


def cost_band(
    manifold: GraspManifold,
    n: ArrayLike,
    alpha: ArrayLike,
    H: CostGrid,
    *,
    T_world_needle: ArrayLike,
    offset_m: float = BAND_OFFSET_M,
    scale: CostScale | None = None,
) -> CostBand:
    """Cells of ``H[i][j]`` at (n[i], alpha[j]); None/NaN/inf entries are infeasible."""
    n_arr, a_arr = np.asarray(n, dtype=float), np.asarray(alpha, dtype=float)
    H_arr = cost_array(H)
    if H_arr.shape != (len(n_arr), len(a_arr)):
        raise ValueError(f"H must be {len(n_arr)} x {len(a_arr)}, got {H_arr.shape}")
    z = np.stack(np.meshgrid(n_arr, a_arr, indexing="ij"), axis=-1)
    T_held = manifold.T_needle_held(z)
    p_needle = T_held[..., :3, 3] - offset_m * T_held[..., :3, 2]
    T = np.asarray(T_world_needle, dtype=float)
    points = p_needle @ T[:3, :3].T + T[:3, 3]
    in_range = np.array([[manifold.range_reason(float(v)) is None] * len(a_arr) for v in n_arr], dtype=bool)
    in_range = in_range.reshape(len(n_arr), len(a_arr))
    scale = scale if scale is not None else CostScale.fit(np.where(in_range, H_arr, np.inf))
    colors, feasible = scale.colors(H_arr)
    return CostBand(points, colors, feasible & in_range, scale, in_range)
