"""The cost map as a 2-D image: n across (tail left, tip right), alpha up; z*, alternatives, current grasp.

Cells are ``cell_px`` square; infeasible cells are red with dark diagonal hatching so they read as "no"
even without colour. Cells outside the needle's usable grasp range (``usable_n``, the box of eq. 12:
too close to the swage or to the point) are grey, hatched the other way, whatever their cost.

Markers: the optimisation path (the iterates of the descent that found z*, the optimum's ``history``)
as magenta dots joined cell to cell, z* a white ring, each alternative a small white square, the
current grasp (the tool projected onto the manifold) a cyan cross. The path is placed at its exact
(n, alpha), not snapped to cells, so a descent within one cell still shows. A colour bar on the right
runs from H_min (bottom) to H_max (top), over the cells in range.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from app.dashboard.colors import CostGrid, CostScale, cost_array, ramp
from app.kinematics.se3 import Array

__all__ = ["CURRENT_RGB", "OPTIMUM_RGB", "OUT_OF_RANGE_RGB", "PATH_RGB", "HeatMap", "heat_map", "range_mask"]

OPTIMUM_RGB = (255, 255, 255)
PATH_RGB = (255, 60, 220)
CURRENT_RGB = (0, 230, 255)
OUT_OF_RANGE_RGB = (110, 110, 110)
_HATCH_RGB = (90, 10, 10)
_RANGE_HATCH_RGB = (60, 60, 60)
_BAR_PX = 10
_GAP_PX = 4


@dataclass(frozen=True)
class HeatMap:
    image: Array  # (rows, cols, 3) uint8
    feasible: Array  # (K_n, K_a) bool
    scale: CostScale
    n: Array
    alpha: Array
    cell_px: int
    in_range: Array  # (K_n, K_a) bool: inside the usable grasp range
    usable_n: tuple[float, float] | None = None

    def reason(self, i: int, j: int) -> str | None:
        """Why cell (i, j) is drawn as out of range, or None (its cost, or infeasibility, is what it shows)."""
        if self.in_range[i, j] or self.usable_n is None:
            return None
        lo, hi = self.usable_n
        side = "the swage" if self.n[i] < lo else "the point"
        return f"outside the usable grasp range n in [{lo:g}, {hi:g}] (too close to {side})"

    def pixel_of(self, z: ArrayLike) -> tuple[int, int]:
        """(row, col) of the pixel at the centre of the cell nearest to z = [n, alpha]."""
        n, alpha = np.asarray(z, dtype=float)
        i = int(np.argmin(np.abs(self.n - n)))
        j = int(np.argmin(np.abs(self.alpha - alpha)))
        half = self.cell_px // 2
        return (len(self.alpha) - 1 - j) * self.cell_px + half, i * self.cell_px + half

    def exact_pixel_of(self, z: ArrayLike) -> tuple[int, int]:
        """(row, col) of z = [n, alpha] placed linearly between the cell centres (clipped to the map)."""
        n, alpha = np.asarray(z, dtype=float)
        i = float(np.interp(n, self.n, np.arange(len(self.n)))) if len(self.n) > 1 else 0.0
        j = float(np.interp(alpha, self.alpha, np.arange(len(self.alpha)))) if len(self.alpha) > 1 else 0.0
        half = self.cell_px / 2.0
        return round((len(self.alpha) - 1 - j) * self.cell_px + half), round(i * self.cell_px + half)


def _paint(image: Array, row: int, col: int, offsets: Sequence[tuple[int, int]], rgb: tuple[int, int, int]) -> None:
    rows, cols = image.shape[:2]
    for dr, dc in offsets:
        r, c = row + dr, col + dc
        if 0 <= r < rows and 0 <= c < cols:
            image[r, c] = rgb


def _ring(radius: int) -> list[tuple[int, int]]:
    return [
        (dr, dc)
        for dr in range(-radius - 1, radius + 2)
        for dc in range(-radius - 1, radius + 2)
        if abs(np.hypot(dr, dc) - radius) < 0.75
    ]


def range_mask(n: Array, alpha_count: int, usable_n: tuple[float, float] | None) -> Array:
    """(K_n, K_a) bool: n[i] within the usable range (everything without one)."""
    if usable_n is None:
        return np.ones((len(n), alpha_count), dtype=bool)
    lo, hi = usable_n
    inside = (n >= lo - 1e-9) & (n <= hi + 1e-9)
    return np.repeat(inside[:, None], alpha_count, axis=1)


def heat_map(
    n: ArrayLike,
    alpha: ArrayLike,
    H: CostGrid,
    *,
    z_star: ArrayLike | None = None,
    alternatives: Sequence[ArrayLike] = (),
    current: ArrayLike | None = None,
    path: Sequence[ArrayLike] = (),
    cell_px: int = 6,
    scale: CostScale | None = None,
    usable_n: tuple[float, float] | None = None,
) -> HeatMap:
    """Render ``H[i][j]`` at (n[i], alpha[j]); None/NaN/inf entries are infeasible, cells with n outside
    ``usable_n`` out of range."""
    if not 2 <= cell_px <= 64:
        raise ValueError(f"cell_px must be in [2, 64], got {cell_px}")
    n_arr, a_arr = np.asarray(n, dtype=float), np.asarray(alpha, dtype=float)
    H_arr = cost_array(H)
    if H_arr.shape != (len(n_arr), len(a_arr)):
        raise ValueError(f"H must be {len(n_arr)} x {len(a_arr)}, got {H_arr.shape}")
    in_range = range_mask(n_arr, len(a_arr), usable_n)
    scale = scale if scale is not None else CostScale.fit(np.where(in_range, H_arr, np.inf))
    colors, feasible = scale.colors(H_arr)
    colors[~in_range] = OUT_OF_RANGE_RGB
    feasible = feasible & in_range
    # Cells: row index counts alpha downwards from the top, column index counts n.
    cells = np.flip(np.transpose(colors, (1, 0, 2)), axis=0)
    body = np.repeat(np.repeat(cells, cell_px, axis=0), cell_px, axis=1)

    def pixels(mask: Array) -> Array:
        return np.repeat(np.repeat(np.flip(mask.T, axis=0), cell_px, axis=0), cell_px, axis=1)

    hatch, outside = pixels(~feasible & in_range), pixels(~in_range)
    rr, cc = np.indices(hatch.shape)
    body[hatch & ((rr + cc) % 4 == 0)] = _HATCH_RGB
    body[outside & ((rr - cc) % 4 == 0)] = _RANGE_HATCH_RGB
    rows = body.shape[0]
    bar = np.repeat(ramp(np.linspace(1.0, 0.0, rows))[:, None, :], _BAR_PX, axis=1)
    image = np.concatenate((body, np.zeros((rows, _GAP_PX, 3), np.uint8), bar), axis=1)
    out = HeatMap(image, feasible, scale, n_arr, a_arr, cell_px, in_range, usable_n)
    points = [out.exact_pixel_of(z) for z in path]
    for (r0, c0), (r1, c1) in itertools.pairwise(points):
        steps = max(abs(r1 - r0), abs(c1 - c0), 1)
        line = [(round(r0 + (r1 - r0) * k / steps) - r0, round(c0 + (c1 - c0) * k / steps) - c0) for k in range(steps)]
        _paint(image, r0, c0, line, PATH_RGB)
    for r, c in points:
        _paint(image, r, c, [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if abs(dr) + abs(dc) < 2], PATH_RGB)
    for z_alt in alternatives:
        r, c = out.pixel_of(z_alt)
        _paint(image, r, c, [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1)], OPTIMUM_RGB)
    if z_star is not None:
        r, c = out.pixel_of(z_star)
        _paint(image, r, c, _ring(max(cell_px // 2 + 1, 3)), OPTIMUM_RGB)
    if current is not None:
        r, c = out.pixel_of(current)
        arm = max(cell_px // 2 + 1, 3)
        _paint(
            image, r, c, [(d, 0) for d in range(-arm, arm + 1)] + [(0, d) for d in range(-arm, arm + 1)], CURRENT_RGB
        )
    return out
