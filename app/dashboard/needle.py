"""The needle as a curved tube, and the planned stitch path of its tip, in the world frame.

The arc is eq. (5)'s grasp-point curve p(n) = (0, -r cos(n theta_a), -r sin(n theta_a)) of
:meth:`app.grasp.manifold.GraspManifold.T_needle_grasp`, n from the tail (0) to the tip (1). The tube
is a ring of ``sides`` vertices around each arc point, in the plane normal to the tangent.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from app.grasp.manifold import GraspManifold
from app.grasp.stitch import Stitch
from app.kinematics.se3 import Array

__all__ = ["NEEDLE_WIRE_RADIUS_M", "TubeMesh", "needle_arc_world", "stitch_tip_path_world", "tube_mesh"]

NEEDLE_WIRE_RADIUS_M = 0.0004  # [m] a 3-0 to 4-0 suture needle's wire (display only)


@dataclass(frozen=True)
class TubeMesh:
    vertices: Array  # (K * sides, 3)
    faces: Array  # (2 * (K - 1) * sides, 3) int32 (draw double-sided)
    centreline: Array  # (K, 3)


def needle_arc_world(manifold: GraspManifold, T_world_needle: ArrayLike, *, count: int = 48) -> Array:
    """``count`` points (count, 3) along the needle's arc, tail to tip, world frame."""
    if count < 2:
        raise ValueError(f"count must be at least 2, got {count}")
    n = np.linspace(0.0, 1.0, count)
    p_needle = manifold.T_needle_grasp(np.stack((n, np.zeros_like(n)), axis=-1))[:, :3, 3]
    T = np.asarray(T_world_needle, dtype=float)
    return p_needle @ T[:3, :3].T + T[:3, 3]


def tube_mesh(centreline: ArrayLike, *, radius_m: float = NEEDLE_WIRE_RADIUS_M, sides: int = 8) -> TubeMesh:
    """A tube of ``radius_m`` around a polyline (K >= 2 points); rings use parallel-transported normals."""
    c = np.asarray(centreline, dtype=float)
    if c.ndim != 2 or c.shape[1] != 3 or len(c) < 2:
        raise ValueError(f"centreline must be (K >= 2, 3), got {c.shape}")
    tangents = np.gradient(c, axis=0)
    tangents /= np.linalg.norm(tangents, axis=1, keepdims=True)
    seed = np.eye(3)[int(np.argmin(np.abs(tangents[0])))]
    normal = np.cross(tangents[0], seed)
    normal /= np.linalg.norm(normal)
    theta = np.linspace(0.0, 2.0 * np.pi, sides, endpoint=False)
    rings = np.empty((len(c), sides, 3))
    for k, t in enumerate(tangents):
        normal = normal - np.dot(normal, t) * t  # parallel transport: no twist along the arc
        normal /= np.linalg.norm(normal)
        binormal = np.cross(t, normal)
        rings[k] = c[k] + radius_m * (np.cos(theta)[:, None] * normal + np.sin(theta)[:, None] * binormal)
    idx = np.arange(len(c) * sides).reshape(len(c), sides)
    a, b = idx[:-1], np.roll(idx[:-1], -1, axis=1)
    c2, d = idx[1:], np.roll(idx[1:], -1, axis=1)
    faces = np.concatenate((np.stack((a, b, d), -1).reshape(-1, 3), np.stack((a, d, c2), -1).reshape(-1, 3)))
    return TubeMesh(rings.reshape(-1, 3), faces.astype(np.int32), c)


def stitch_tip_path_world(manifold: GraspManifold, stitch: Stitch, *, count: int = 64) -> Array:
    """The needle tip's planned path (count, 3) over the stitch s in [0, 1], world frame."""
    T_wn = stitch.T_world_needle(np.linspace(0.0, 1.0, count))
    p_tip_needle = manifold.T_needle_grasp(np.array([1.0, 0.0]))[:3, 3]
    return np.einsum("kij,j->ki", T_wn[:, :3, :3], p_tip_needle) + T_wn[:, :3, 3]
