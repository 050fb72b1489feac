"""The stitch site: a tissue pad on the tissue surface with the insertion and exit points marked."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.kinematics.se3 import Array, make_transform
from app.models.descriptions import StitchDescription

__all__ = ["PAD_MARGIN_M", "PAD_THICKNESS_M", "TissuePad", "tissue_pad"]

PAD_MARGIN_M = 0.015  # [m] pad beyond the bite on each side (display only)
PAD_THICKNESS_M = 0.004  # [m]


@dataclass(frozen=True)
class TissuePad:
    T_world_pad: Array  # (4, 4) centre of the pad's top face; z along the tissue normal, x along the bite
    size_m: tuple[float, float, float]  # box extent along the pad's x, y, z
    insertion_world: Array | None  # (3,) None for a stitch given as a trajectory file
    exit_world: Array | None


def tissue_pad(stitch: StitchDescription) -> TissuePad:
    """The pad under a geometric stitch, or a default pad at the world origin for a sampled one."""
    normal = np.asarray(stitch.tissue_normal, dtype=float)
    normal /= np.linalg.norm(normal)
    if stitch.insertion_point_m is None or stitch.exit_point_m is None:
        return TissuePad(np.eye(4), (0.05, 0.05, PAD_THICKNESS_M), None, None)
    p_in = np.asarray(stitch.insertion_point_m, dtype=float)
    p_out = np.asarray(stitch.exit_point_m, dtype=float)
    bite = p_out - p_in
    x = bite - np.dot(bite, normal) * normal
    x /= np.linalg.norm(x)
    R = np.stack((x, np.cross(normal, x), normal), axis=-1)
    width = float(np.linalg.norm(bite)) + 2.0 * PAD_MARGIN_M
    T = make_transform(R, (p_in + p_out) / 2.0)
    return TissuePad(T, (width, 2.0 * PAD_MARGIN_M + 0.01, PAD_THICKNESS_M), p_in, p_out)
