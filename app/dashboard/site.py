"""The stitch site: a tissue pad on the tissue surface with the insertion and exit points marked, and the
camera a new viewer starts with (framing the needle and the tool, from above the tissue, beside the shaft)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from app.kinematics.se3 import Array, make_transform
from app.models.descriptions import StitchDescription

__all__ = ["PAD_MARGIN_M", "PAD_THICKNESS_M", "CameraPose", "TissuePad", "initial_camera", "tissue_pad"]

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


@dataclass(frozen=True)
class CameraPose:
    position: Array  # (3,) world [m]
    look_at: Array  # (3,)
    up: Array  # (3,) unit, the tissue normal


def initial_camera(
    T_world_needle: ArrayLike, rcm_world: ArrayLike, tissue_normal: ArrayLike, needle_radius_m: float
) -> CameraPose:
    """Look at the needle from 8 cm + 3 radii away (a 26 mm needle fills the view, the paper's 0.11 m one
    too), 45 degrees above the tissue, from the side of the shaft (perpendicular to the RCM's direction in
    the tissue plane) so the shaft, the jaws and the needle do not hide each other."""
    centre = np.asarray(T_world_needle, dtype=float)[:3, 3]
    up = np.asarray(tissue_normal, dtype=float)
    up = up / np.linalg.norm(up)
    to_rcm = np.asarray(rcm_world, dtype=float) - centre
    in_plane = to_rcm - np.dot(to_rcm, up) * up
    if np.linalg.norm(in_plane) < 1e-9:  # the RCM straight above: any horizontal side will do
        in_plane = np.eye(3)[int(np.argmin(np.abs(up)))] - up * up[int(np.argmin(np.abs(up)))]
    side = np.cross(up, in_plane / np.linalg.norm(in_plane))
    direction = (side + up) / np.linalg.norm(side + up)
    distance = 0.08 + 3.0 * float(needle_radius_m)
    return CameraPose(centre + distance * direction, centre.copy(), up)
