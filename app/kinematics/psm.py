"""PSM kinematics, batched in numpy: forward kinematics, geometric Jacobian and its derivative,
and closed-form inverse kinematics.

Frames follow the modified-DH table of ``robots/psm_classic.yaml``: joint i turns (or slides)
about z_i of DH frame i. Everything is in the PSM base frame, centred on the remote centre of
motion (RCM). The Pinocchio model of :mod:`app.models.pinocchio_models` is the reference these
functions are tested against; they exist because the optimiser needs them on tens of thousands of
poses at once, where a per-call library is too slow.

Inverse kinematics. The wrist-pitch point P_w (origin of DH frames 4 and 5) lies on the shaft,
which passes through the RCM, and the last link (length a_6) runs from P_w to the origin of frame 6,
perpendicular to the wrist-yaw axis z_6. With the RCM, the target point and z_6 known, P_w is
p_6 + a_6 u, u the unit component of (RCM - p_6) normal to z_6. (The other root, p_6 - a_6 u,
puts |q5| beyond 90 degrees, outside every limit profile, and is not returned.) The shaft then
gives q1, q2, q3, and the wrist axes give q4, q5, q6. For one tool pose the solution is unique up
to 2 pi turns of the roll q4; the "wrist-flipped" solution (q4 + pi, -q5) reaches the same pose
turned by pi about the approach axis z_tip, which for the symmetric jaws is the same grasp. The
grasp layer (:mod:`app.grasp.cost`) enumerates those branches.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numpy.typing import ArrayLike

from app.errors import DescriptionError
from app.kinematics.se3 import Array, cross
from app.models.descriptions import PsmDescription

__all__ = ["ChainFrames", "IkCode", "IkSolution", "PsmKinematics"]

# Below this norm a direction is taken as undefined (a kinematic singularity of the IK).
_DEGENERATE = 1e-12


class IkCode(IntEnum):
    """Why an inverse-kinematics target has no solution (0: it has one)."""

    OK = 0
    NEAR_RCM = 1
    WRIST_AXIS_THROUGH_RCM = 2
    SHAFT_ALONG_PITCH_AXIS = 3
    NOT_FINITE = 4

    def describe(self) -> str:
        return {
            IkCode.OK: "reachable",
            IkCode.NEAR_RCM: "target within the RCM exclusion radius (the dVRK refuses it)",
            IkCode.WRIST_AXIS_THROUGH_RCM: "wrist-yaw axis passes through the RCM (wrist singular)",
            IkCode.SHAFT_ALONG_PITCH_AXIS: "shaft along the outer-pitch axis (yaw undefined)",
            IkCode.NOT_FINITE: "target pose is not finite",
        }[self]


@dataclass(frozen=True)
class ChainFrames:
    """DH frames of one or many configurations: joint origins o_i, joint axes z_i, tool-tip pose."""

    origins: Array  # (..., 6, 3) [m], base frame
    axes: Array  # (..., 6, 3) unit, base frame
    T_base_tip: Array  # (..., 4, 4)


@dataclass(frozen=True)
class IkSolution:
    q: Array  # (..., 6) [rad, rad, m, rad, rad, rad]; NaN where code != OK
    code: Array  # (...,) int, IkCode values

    @property
    def ok(self) -> Array:
        return self.code == IkCode.OK


def _wrap(angle: Array) -> Array:
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


@dataclass(frozen=True)
class PsmKinematics:
    """Batched kinematics of one PSM description. Build it with :meth:`from_description`."""

    names: tuple[str, ...]
    alpha: Array
    a: Array
    theta_offset: Array
    d_offset: Array
    prismatic: Array  # bool (6,)
    R_6_tip: Array
    p_6_tip: Array
    rcm_exclusion_m: float

    @classmethod
    def from_description(cls, desc: PsmDescription) -> PsmKinematics:
        joints = desc.joints
        kin = cls(
            names=tuple(j.name for j in joints),
            alpha=np.array([j.alpha for j in joints]),
            a=np.array([j.a_m for j in joints]),
            theta_offset=np.array([j.theta_offset for j in joints]),
            d_offset=np.array([j.d_m for j in joints]),
            prismatic=np.array([j.type == "prismatic" for j in joints]),
            R_6_tip=np.array(desc.tool_tip.rotation, dtype=float),
            p_6_tip=np.array(desc.tool_tip.translation_m, dtype=float),
            rcm_exclusion_m=desc.rcm_exclusion_radius_m,
        )
        kin._check_structure(desc.name)
        return kin

    def _check_structure(self, source: str) -> None:
        """The closed-form IK assumes the dVRK PSM's structure; refuse any other chain."""
        expected_alpha = np.array([1, -1, 1, 0, -1, -1]) * np.pi / 2
        ok = (
            np.allclose(self.alpha, expected_alpha)
            and np.allclose(self.a[:5], 0.0)
            and np.allclose(self.d_offset[[0, 1, 4, 5]], 0.0)
            and list(self.prismatic) == [False, False, True, False, False, False]
            and np.allclose(self.theta_offset[:3], [np.pi / 2, -np.pi / 2, 0.0])
            and self.a[5] > 0.0
        )
        if not ok:
            raise DescriptionError(
                source,
                "joints",
                "closed-form PSM IK needs the dVRK PSM structure (RCM yaw-pitch-insertion, roll, pitch-yaw wrist)",
            )

    # ------------------------------------------------------------------ forward kinematics
    def _link_transforms(self, q: Array) -> Array:
        """A_i(q_i) = RotX(alpha) TransX(a) RotZ(theta) TransZ(d), shape (..., 6, 4, 4)."""
        theta = np.where(self.prismatic, self.theta_offset, q + self.theta_offset)
        d = np.where(self.prismatic, q + self.d_offset, self.d_offset)
        ct, st = np.cos(theta), np.sin(theta)
        ca, sa = np.cos(self.alpha), np.sin(self.alpha)
        A = np.zeros((*q.shape, 4, 4))
        A[..., 0, 0] = ct
        A[..., 0, 1] = -st
        A[..., 0, 3] = self.a
        A[..., 1, 0] = st * ca
        A[..., 1, 1] = ct * ca
        A[..., 1, 2] = -sa
        A[..., 1, 3] = -sa * d
        A[..., 2, 0] = st * sa
        A[..., 2, 1] = ct * sa
        A[..., 2, 2] = ca
        A[..., 2, 3] = ca * d
        A[..., 3, 3] = 1.0
        return A

    def frames(self, q: ArrayLike) -> ChainFrames:
        q = np.asarray(q, dtype=float)
        A = self._link_transforms(q)
        T = A[..., 0, :, :]
        origins = [T[..., :3, 3]]
        axes = [T[..., :3, 2]]
        for i in range(1, 6):
            T = T @ A[..., i, :, :]
            origins.append(T[..., :3, 3])
            axes.append(T[..., :3, 2])
        tip = np.empty_like(T)
        tip[..., :3, :3] = T[..., :3, :3] @ self.R_6_tip
        tip[..., :3, 3] = T[..., :3, 3] + T[..., :3, :3] @ self.p_6_tip
        tip[..., 3, :] = (0.0, 0.0, 0.0, 1.0)
        return ChainFrames(np.stack(origins, axis=-2), np.stack(axes, axis=-2), tip)

    def fk(self, q: ArrayLike) -> Array:
        """Tool-tip pose T_base_tip, shape (..., 4, 4)."""
        return self.frames(q).T_base_tip

    # ------------------------------------------------------------------ Jacobians
    def jacobian(self, frames: ChainFrames) -> Array:
        """Geometric Jacobian at the tool tip, base frame: rows [v; w], shape (..., 6, 6)."""
        p = frames.T_base_tip[..., None, :3, 3]
        z = frames.axes
        lin = np.where(self.prismatic[:, None], z, cross(z, p - frames.origins))
        ang = np.where(self.prismatic[:, None], 0.0, z)
        return np.concatenate((np.swapaxes(lin, -1, -2), np.swapaxes(ang, -1, -2)), axis=-2)

    def jacobian_derivative(self, frames: ChainFrames, J: Array) -> Array:
        """dJ[:, k] / dq_i as an array ``H[..., i, :, k]`` of shape (..., 6, 6, 6).

        For i < k (i revolute) the column k turns rigidly with joint i: z_i x J_k.
        For i >= k (k revolute) the tip moves while axis k stays: [z_k x Jv_i; 0].
        Prismatic joints never rotate anything distal, so they contribute only through the tip.
        """
        z = frames.axes  # (..., 6, 3)
        Jv = np.swapaxes(J[..., :3, :], -1, -2)  # (..., 6, 3), row k = Jv_k
        Jw = np.swapaxes(J[..., 3:, :], -1, -2)
        revolute = ~self.prismatic
        # Proximal: i < k, i revolute.
        prox_v = cross(z[..., :, None, :], Jv[..., None, :, :])  # [i, k] = z_i x Jv_k
        prox_w = cross(z[..., :, None, :], Jw[..., None, :, :])
        # Distal: i >= k, k revolute: [z_k x Jv_i; 0].
        dist_v = cross(z[..., None, :, :], Jv[..., :, None, :])  # [i, k] = z_k x Jv_i
        idx = np.arange(6)
        proximal = (idx[:, None] < idx[None, :]) & revolute[:, None]
        distal = (idx[:, None] >= idx[None, :]) & revolute[None, :]
        lin = np.where(proximal[..., None], prox_v, 0.0) + np.where(distal[..., None], dist_v, 0.0)
        ang = np.where(proximal[..., None], prox_w, 0.0)
        # (..., i, k, 3) -> (..., i, 6 rows, k)
        return np.concatenate((np.swapaxes(lin, -1, -2), np.swapaxes(ang, -1, -2)), axis=-2)

    # ------------------------------------------------------------------ inverse kinematics
    def ik(self, T_base_tip: ArrayLike) -> IkSolution:
        """Closed-form IK of each tool-tip pose (see the module docstring); q4 in (-pi, pi]."""
        T = np.asarray(T_base_tip, dtype=float)
        R6 = T[..., :3, :3] @ self.R_6_tip.T
        p6 = T[..., :3, 3] - R6 @ self.p_6_tip
        z6 = R6[..., :, 2]
        code = np.zeros(T.shape[:-2], dtype=np.int64)
        finite = np.all(np.isfinite(T[..., :3, :]), axis=(-1, -2))
        code[~finite] = IkCode.NOT_FINITE
        code[(np.linalg.norm(T[..., :3, 3], axis=-1) < self.rcm_exclusion_m) & (code == 0)] = IkCode.NEAR_RCM

        to_rcm = -p6
        perp = to_rcm - np.sum(to_rcm * z6, axis=-1, keepdims=True) * z6
        perp_norm = np.linalg.norm(perp, axis=-1)
        code[(perp_norm < _DEGENERATE) & (code == 0)] = IkCode.WRIST_AXIS_THROUGH_RCM
        u = perp / np.where(perp_norm < _DEGENERATE, 1.0, perp_norm)[..., None]
        a6 = self.a[5]
        p_wrist = p6 + a6 * u
        shaft = np.linalg.norm(p_wrist, axis=-1)
        z3 = p_wrist / np.where(shaft < _DEGENERATE, 1.0, shaft)[..., None]
        horiz = np.hypot(z3[..., 0], z3[..., 2])
        code[(horiz < _DEGENERATE) & (code == 0)] = IkCode.SHAFT_ALONG_PITCH_AXIS

        # z3 = (sin q1 cos q2, -sin q2, -cos q1 cos q2) for the PSM offsets (+pi/2, -pi/2).
        q1 = np.arctan2(z3[..., 0], -z3[..., 2])
        q2 = np.arctan2(-z3[..., 1], horiz)
        q3 = shaft - self.d_offset[2] - self.d_offset[3]
        zeros = np.zeros_like(q1)
        A = self._link_transforms(np.stack((q1, q2, zeros, zeros, zeros, zeros), axis=-1))
        R3 = (A[..., 0, :3, :3] @ A[..., 1, :3, :3]) @ A[..., 2, :3, :3]  # independent of q3

        x5 = -u
        z5 = cross(x5, z6)  # y5 = z6 (alpha_6 = -pi/2), so z5 = x5 x y5
        z5_3 = np.einsum("...ji,...j->...i", R3, z5)
        q4 = np.arctan2(-z5_3[..., 0], z5_3[..., 1]) - self.theta_offset[3]
        x5_3 = np.einsum("...ji,...j->...i", R3, x5)
        c4, s4 = np.cos(q4 + self.theta_offset[3]), np.sin(q4 + self.theta_offset[3])
        x5_4x = c4 * x5_3[..., 0] + s4 * x5_3[..., 1]
        q5p = np.arctan2(-x5_3[..., 2], x5_4x)  # x5 in frame 4 = (cos q5', 0, -sin q5')
        q5 = _wrap(q5p - self.theta_offset[4])
        # R6 = R5 RotX(-pi/2) RotZ(q6'): the frame before RotZ has x' = x5 and z' = z6.
        yp = cross(z6, x5)
        c6 = np.sum(x5 * R6[..., :, 0], axis=-1)
        s6 = np.sum(yp * R6[..., :, 0], axis=-1)
        q6 = _wrap(np.arctan2(s6, c6) - self.theta_offset[5])
        q = np.stack((q1, q2, q3, _wrap(q4), q5, q6), axis=-1)
        q[code != IkCode.OK] = np.nan
        return IkSolution(q=q, code=code)
