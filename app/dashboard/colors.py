"""The cost colour scale: H mapped monotonically onto a ramp of rising lightness; infeasible cells apart.

The ramp is viridis-like (dark purple, blue, teal, green, yellow): its lightness rises monotonically, so
a cheaper grasp is always darker, also in grey print. Infeasible grasps (H = +inf or NaN) are drawn in
``INFEASIBLE_RGB``, a red the ramp never reaches. The scale is logarithmic in H - H_min so that the
basin around z* stays readable next to the large costs near joint limits.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from app.kinematics.se3 import Array

__all__ = ["INFEASIBLE_RGB", "RAMP_RGB", "CostGrid", "CostScale", "cost_array", "ramp", "relative_luminance"]

CostGrid = Sequence[Sequence[float | None]] | Array  # H[i][j]; None (JSON null), NaN or inf: infeasible

# Anchors of the ramp, low to high, sRGB 0-255 (lightness rises along it).
RAMP_RGB = np.array([[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]], dtype=float)
INFEASIBLE_RGB = (215, 38, 38)


def cost_array(H: CostGrid) -> Array:
    """H as a float array with +inf where a cell is infeasible (None, NaN or inf)."""
    if isinstance(H, np.ndarray):
        out = H.astype(float)
    else:
        out = np.array([[np.inf if v is None else float(v) for v in row] for row in H], dtype=float)
    out[~np.isfinite(out)] = np.inf
    return out


def ramp(t: ArrayLike) -> Array:
    """Colours (..., 3) uint8 of positions t in [0, 1] (clipped) along :data:`RAMP_RGB`."""
    t_arr = np.clip(np.asarray(t, dtype=float), 0.0, 1.0)
    x = t_arr * (len(RAMP_RGB) - 1)
    lo = np.minimum(np.floor(x).astype(int), len(RAMP_RGB) - 2)
    f = (x - lo)[..., None]
    rgb = RAMP_RGB[lo] * (1.0 - f) + RAMP_RGB[lo + 1] * f
    return np.rint(rgb).astype(np.uint8)


def relative_luminance(rgb: ArrayLike) -> Array:
    """Rec. 709 luma of sRGB colours (..., 3) in [0, 255] (for the monotonicity check)."""
    c = np.asarray(rgb, dtype=float)
    return 0.2126 * c[..., 0] + 0.7152 * c[..., 1] + 0.0722 * c[..., 2]


@dataclass(frozen=True)
class CostScale:
    """Maps H onto [0, 1]: t = log1p(H - H_min) / log1p(H_max - H_min) over the feasible cells."""

    H_min: float
    H_max: float

    @classmethod
    def fit(cls, H: ArrayLike) -> CostScale:
        values = np.asarray(H, dtype=float)
        finite = values[np.isfinite(values)]
        if finite.size == 0:
            return cls(0.0, 1.0)
        return cls(float(finite.min()), float(finite.max()))

    def position(self, H: ArrayLike) -> Array:
        """t in [0, 1] for finite H (monotone non-decreasing in H); NaN where H is not finite."""
        values = np.asarray(H, dtype=float)
        span = np.log1p(max(self.H_max - self.H_min, 0.0))
        with np.errstate(invalid="ignore"):
            rel = np.log1p(np.clip(values - self.H_min, 0.0, None))
        t = rel / span if span > 0.0 else np.zeros_like(rel)
        return np.where(np.isfinite(values), np.clip(t, 0.0, 1.0), np.nan)

    def colors(self, H: ArrayLike) -> tuple[Array, Array]:
        """(colours (..., 3) uint8, feasible mask): infeasible cells get :data:`INFEASIBLE_RGB`."""
        t = self.position(H)
        feasible = np.isfinite(t)
        rgb = ramp(np.where(feasible, t, 0.0))
        rgb[~feasible] = INFEASIBLE_RGB
        return rgb, feasible

    def legend(self, steps: int = 5) -> list[tuple[float, tuple[int, int, int]]]:
        """``steps`` (H, colour) pairs from H_min to H_max, evenly spaced along the colour ramp."""
        t = np.linspace(0.0, 1.0, steps)
        H = self.H_min + np.expm1(t * np.log1p(max(self.H_max - self.H_min, 0.0)))
        return [(float(h), tuple(int(c) for c in ramp(ti))) for h, ti in zip(H, t, strict=True)]  # type: ignore[misc]
