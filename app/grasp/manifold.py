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

Where the jaws hold it. The dVRK's tool tip (measured_cp) is the jaw hinge, on the wrist-yaw axis;
the needle sits a distance d further along the jaws, on the approach axis z_tip:

    T_tip_grasp = Trans(0, 0, d),   T_needle_tip(z) = T_needle_held(z) T_tip_grasp^-1,

T_needle_held(z) being eq. (5)'s grasp frame in the tool-tip axes. With d = 0 (the paper's hinge
grasp) alpha only turns the wrist-yaw joint about the grasp point; with d > 0 it moves the hinge,
hence the whole arm. d comes from the instrument (``robots/psm_classic.yaml``, ``grasp``) unless a
scenario sets it.

Usable range. The box of eq. (12) is n in [n-, n+], alpha in [alpha-, alpha+]: [n-, n+] is the
needle's usable range (surgical practice keeps the jaws off the swage and the point), [0, 1] for
the paper's needle. Projection (:meth:`GraspManifold.project`) still finds the nearest point on the
whole needle, and says whether it lies in that range.
"""

from __future__ import annotations

import dataclasses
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
    in_range: bool  # n within the usable range [n-, n+] of the box


@dataclass(frozen=True)
class GraspManifold:
    """Grasps z = [n, alpha] of one needle within the box of eq. (12)."""

    radius_m: float
    arc_rad: float
    n_max: float = 1.0
    alpha_min: float = -np.pi / 2
    alpha_max: float = np.pi / 2
    n_min: float = 0.0
    grasp_distance_m: float = 0.0  # d: the grasp point's distance along the jaws from the hinge [m]

    def __post_init__(self) -> None:
        if not (0.0 <= self.n_min < self.n_max <= 1.0):
            raise InvalidGraspError(f"the usable range needs 0 <= n- < n+ <= 1, got [{self.n_min}, {self.n_max}]")
        if not (np.isfinite(self.grasp_distance_m) and self.grasp_distance_m >= 0.0):
            raise InvalidGraspError(f"grasp_distance_m must be finite and >= 0, got {self.grasp_distance_m!r}")

    @classmethod
    def from_description(
        cls, needle: NeedleDescription, box: GraspBox, *, grasp_distance_m: float = 0.0
    ) -> GraspManifold:
        return cls(
            radius_m=needle.radius,
            arc_rad=needle.arc,
            n_min=needle.usable_n[0] if box.n_min is None else box.n_min,
            n_max=needle.usable_n[1] if box.n_max is None else box.n_max,
            alpha_min=float(np.radians(box.alpha_min_deg)),
            alpha_max=float(np.radians(box.alpha_max_deg)),
            grasp_distance_m=grasp_distance_m,
        )

    @property
    def arc_length_m(self) -> float:
        return self.radius_m * self.arc_rad

    def whole_needle(self) -> GraspManifold:
        """The same needle and grasp distance with the box over the whole needle, n in [0, 1]."""
        return dataclasses.replace(self, n_min=0.0, n_max=1.0)

    @property
    def T_tip_grasp(self) -> Array:
        """The grasp point in the tool-tip frame: Trans(0, 0, d), along the jaws (4x4)."""
        T = np.eye(4)
        T[2, 3] = self.grasp_distance_m
        return T

    def range_reason(self, n: float, tolerance: float = 1e-12) -> str | None:
        """Why a grasp at n is out of the usable range (by more than ``tolerance`` in n), or None when inside."""
        tol = tolerance
        if self.n_min - tol <= n <= self.n_max + tol:
            return None
        side = "the swage" if n < self.n_min else "the point"
        return (
            f"outside the usable grasp range n in [{self.n_min:g}, {self.n_max:g}] (n = {n:.3f} is too close to {side})"
        )

    @property
    def lower(self) -> Array:
        return np.array([self.n_min, self.alpha_min])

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
                f"z outside the grasp box: n in [{self.n_min:g}, {self.n_max:g}], alpha in "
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

    def T_needle_held(self, z: ArrayLike) -> Array:
        """Grasp frame at the grasp point in the dVRK tool-tip axes: T_needle_grasp(z) R_PAPER_TO_TIP."""
        T = self.T_needle_grasp(z)
        T[..., :3, :3] = T[..., :3, :3] @ R_PAPER_TO_TIP
        return T

    def T_needle_tip(self, z: ArrayLike) -> Array:
        """The tool tip (jaw hinge) holding the needle at z: T_needle_held(z) T_tip_grasp^-1."""
        T = self.T_needle_held(z)
        T[..., :3, 3] -= self.grasp_distance_m * T[..., :3, 2]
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
        """Nearest grasp on the whole needle to a tool-tip pose given in the needle frame (jaw symmetry
        included); the point held is the grasp point, d along the jaws from the tip."""
        T = np.asarray(T_needle_tip, dtype=float) @ self.T_tip_grasp
        p = T[:3, 3]
        phi = float(np.arctan2(-p[2], -p[1]))
        if phi < -np.pi / 2:  # angles past the tail wrap to just under 2 pi
            phi += 2 * np.pi
        n_raw = phi / self.arc_rad
        n = float(np.clip(n_raw, 0.0, 1.0))
        best: GraspProjection | None = None
        for flipped in (False, True):
            R_tip = T[:3, :3] @ (R_JAW_FLIP if flipped else np.eye(3))
            R_paper = R_tip @ R_PAPER_TO_TIP.T
            Rp = self.T_needle_grasp(np.array([n, 0.0]))[:3, :3]
            M = Rp.T @ R_paper  # ~ Ry(alpha) when the tangent is aligned
            alpha = float(np.clip(np.arctan2(M[0, 2], M[2, 2]), self.alpha_min, self.alpha_max))
            z = np.array([n, alpha])
            Tz = self.T_needle_held(z)
            R_err = Tz[:3, :3].T @ R_tip
            angle = float(np.arccos(np.clip((np.trace(R_err) - 1.0) / 2.0, -1.0, 1.0)))
            dist = float(np.linalg.norm(Tz[:3, 3] - p))
            candidate = GraspProjection(
                z, dist, angle, flipped, bool(0.0 <= n_raw <= 1.0), self.range_reason(n) is None
            )
            if best is None or angle < best.angle_residual_rad:
                best = candidate
        assert best is not None
        return best
