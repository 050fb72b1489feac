"""The needle grasp manifold: eq. (5) grasp frames, eq. (6) grasp Jacobian, projection onto it.

Conventions. The needle frame F_n has its origin at the arc's centre and x_n normal to the needle
plane; the arc lies in the y-z plane, p(n) = (0, -r cos(n theta_a), -r sin(n theta_a)), with the
tail at n = 0 and the tip at n = 1. For the paper's half-circle theta_a = pi and eq. (5) is exactly
the paper's: y_g is the needle tangent, z_g points from the grasp point to the centre, x_g = x_n.

Map to the dVRK tool tip. The paper aligns y_e with the needle tangent; on the dVRK the needle held
across the jaws lies along the jaw hinge, x_tip. The paper's approach axis is x_e: it calls its
z0 = [0, 0] a grasp "normal to the needle sagittal plane", which with eq. (5) (x_g = x_n at
alpha = 0) is only true if the approach is x_e. (With z_e as the approach, every grasp near
alpha = 0 would point the jaws at the needle centre and no half-turn stitch could be followed
within a +-90 degree wrist.) So

    x_tip = y_e,  y_tip = z_e,  z_tip = x_e,   i.e.  T_needle_tip = T_needle_grasp(z) R_PAPER_TO_TIP,

R_PAPER_TO_TIP = [[0, 0, 1], [1, 0, 0], [0, 1, 0]] (a cyclic permutation of the axes). The jaws are
symmetric: the same physical grasp is also held as T_needle_tip RotZ(pi) (tangent along -x_tip),
which the cost layer treats as a second IK branch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from app.errors import InvalidGraspError
from app.kinematics.se3 import Array, make_transform, rot_y, rot_z
from app.models.descriptions import GraspBox, NeedleDescription

__all__ = ["R_JAW_FLIP", "R_PAPER_TO_TIP", "GraspManifold", "GraspProjection"]

R_PAPER_TO_TIP = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # T_tip = T_paper @ R
R_JAW_FLIP = rot_z(np.pi)


@dataclass(frozen=True)
class GraspProjection:
    """The grasp z nearest to a tool pose, and how far the pose is from it."""

    z: Array  # (2,)
    position_residual_m: float
    angle_residual_rad: float
    jaw_flipped: bool
    on_arc: bool  # False when the nearest arc point is an end of the needle (n clipped)


@dataclass(frozen=True)
class GraspManifold:
    """Grasps z = [n, alpha] of one needle within the box of eq. (12)."""

    radius_m: float
    arc_rad: float
    n_max: float = 1.0
    alpha_min: float = -np.pi / 2
    alpha_max: float = np.pi / 2

    @classmethod
    def from_description(cls, needle: NeedleDescription, box: GraspBox) -> GraspManifold:
        return cls(
            radius_m=needle.radius,
            arc_rad=needle.arc,
            n_max=box.n_max,
            alpha_min=float(np.radians(box.alpha_min_deg)),
            alpha_max=float(np.radians(box.alpha_max_deg)),
        )

    @property
    def lower(self) -> Array:
        return np.array([0.0, self.alpha_min])

    @property
    def upper(self) -> Array:
        return np.array([self.n_max, self.alpha_max])

    def check(self, z: ArrayLike) -> Array:
        """Return z as a float array (..., 2) or raise :class:`InvalidGraspError`."""
        z = np.asarray(z, dtype=float)
        if z.shape[-1:] != (2,):
            raise InvalidGraspError(f"z must have the shape (..., 2) = [n, alpha], got {z.shape}")
        if not np.all(np.isfinite(z)):
            raise InvalidGraspError("z must be finite (got NaN or inf)")
        tol = 1e-12
        if np.any(z < self.lower - tol) or np.any(z > self.upper + tol):
            raise InvalidGraspError(
                f"z outside the grasp box: n in [0, {self.n_max:g}], alpha in "
                f"[{self.alpha_min:.4f}, {self.alpha_max:.4f}] rad; got {np.round(z, 6).tolist()}"
            )
        return z

    def clip(self, z: ArrayLike) -> Array:
        """Projection onto the box of eq. (12)."""
        return np.clip(np.asarray(z, dtype=float), self.lower, self.upper)

    def T_needle_grasp(self, z: ArrayLike) -> Array:
        """Eq. (5), paper's end-effector convention, shape (..., 4, 4)."""
        z = np.asarray(z, dtype=float)
        phi = z[..., 0] * self.arc_rad
        c, s = np.cos(phi), np.sin(phi)
        Rp = np.zeros((*phi.shape, 3, 3))
        Rp[..., 0, 0] = 1.0
        Rp[..., 1, 1] = s
        Rp[..., 1, 2] = c
        Rp[..., 2, 1] = -c
        Rp[..., 2, 2] = s
        position = np.stack((np.zeros_like(phi), -self.radius_m * c, -self.radius_m * s), axis=-1)
        return make_transform(Rp @ rot_y(z[..., 1]), position)

    def T_needle_tip(self, z: ArrayLike) -> Array:
        """Grasp frame in the dVRK tool-tip convention: T_needle_grasp(z) R_PAPER_TO_TIP."""
        T = self.T_needle_grasp(z)
        T[..., :3, :3] = T[..., :3, :3] @ R_PAPER_TO_TIP
        return T

    def grasp_jacobian(self, z: ArrayLike) -> Array:
        """Eq. (6): J_g(z), shape (..., 6, 2), twist [v of the grasp point; w] in the needle frame."""
        z = np.asarray(z, dtype=float)
        phi = z[..., 0] * self.arc_rad
        tangent = np.stack((np.zeros_like(phi), np.sin(phi), -np.cos(phi)), axis=-1)
        normal = np.broadcast_to(np.array([1.0, 0.0, 0.0]), tangent.shape)
        Jg = np.zeros((*phi.shape, 6, 2))
        Jg[..., :3, 0] = self.arc_rad * self.radius_m * tangent
        Jg[..., 3:, 0] = self.arc_rad * normal
        Jg[..., 3:, 1] = tangent
        return Jg

    def project(self, T_needle_tip: ArrayLike) -> GraspProjection:
        """Nearest grasp to a tool-tip pose given in the needle frame (jaw symmetry included)."""
        T = np.asarray(T_needle_tip, dtype=float)
        p = T[:3, 3]
        phi = float(np.arctan2(-p[2], -p[1]))
        if phi < -np.pi / 2:  # angles past the tail wrap to just under 2 pi
            phi += 2 * np.pi
        n_raw = phi / self.arc_rad
        n = float(np.clip(n_raw, 0.0, self.n_max))
        best: GraspProjection | None = None
        for flipped in (False, True):
            R_tip = T[:3, :3] @ (R_JAW_FLIP if flipped else np.eye(3))
            R_paper = R_tip @ R_PAPER_TO_TIP.T
            Rp = self.T_needle_grasp(np.array([n, 0.0]))[:3, :3]
            M = Rp.T @ R_paper  # ~ Ry(alpha) when the tangent is aligned
            alpha = float(np.clip(np.arctan2(M[0, 2], M[2, 2]), self.alpha_min, self.alpha_max))
            z = np.array([n, alpha])
            Tz = self.T_needle_tip(z)
            R_err = Tz[:3, :3].T @ R_tip
            angle = float(np.arccos(np.clip((np.trace(R_err) - 1.0) / 2.0, -1.0, 1.0)))
            dist = float(np.linalg.norm(Tz[:3, 3] - p))
            candidate = GraspProjection(z, dist, angle, flipped, bool(0.0 <= n_raw <= self.n_max))
            if best is None or angle < best.angle_residual_rad:
                best = candidate
        assert best is not None
        return best
