"""MTM kinematics on Pinocchio for the guidance law (eqs. 20–22): tip pose, geometric and analytical
Jacobians, the analytical Jacobian's time derivative and the wrench map w_h -> w_h,A.

Frames and conventions. ``base`` is the MTM base (DH frame 0), ``tip`` is DH frame 7. Twists and
wrenches at the tip are LOCAL_WORLD_ALIGNED: applied at the tip origin, expressed in base axes;
twist = [v, omega], wrench = [force, torque].

Orientation error representation. The pose error with respect to a target T_base_target is

    e = [p - p_d ; phi],   phi = log(R R_d^T)  (rotation vector, base axes, |phi| < pi)

so e = -x~ of eq. (22). Differentiating R R_d^T = exp(phi^) with R_d fixed gives
omega = J_l(phi) phi_dot, J_l the left Jacobian of SO(3), hence the analytical Jacobian

    J_A = E(phi) J,   E(phi) = blockdiag(I_3, J_l^{-1}(phi)),

and phi_ddot = J_l^{-1} omega_dot + d/dt(J_l^{-1}) omega. Because e is a global coordinate for the
error (not a small-angle approximation), feedback linearisation in e makes eq. (22) exactly linear
and decoupled for any |phi| < pi, not only near the target; at phi = 0, E = I and J_A = J.

Wrench map. Power is the same in both coordinates, w_h^T [v; omega] = w_h,A^T e_dot, so
w_h,A = E^{-T} w_h = [f ; J_l(phi)^T tau] and, back, w_h = E^T w_h,A.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from app.errors import NeedleGuideError
from app.kinematics.se3 import Array
from app.models.pinocchio_models import TIP_FRAME

__all__ = [
    "AnalyticTipState",
    "MtmKinematics",
    "MtmTipState",
    "pose_error",
    "rotvec_jacobian_inverse",
    "rotvec_jacobian_inverse_dot",
    "wrench_body_from_world",
]

# Below this angle [rad] the closed forms of beta(theta) cancel catastrophically; use the series.
_SERIES_ANGLE_RAD = 0.1

# The maths of J_l^{-1} and of the analytic state is compiled (numba, cached on disk): the guidance runs it
# every 1 kHz period, where numpy's per-call overhead on 3x3 and 6x7 arrays cost most of a millisecond on a
# slow 2-core machine. Written out with Phi^2 = phi phi^T - |phi|^2 I and
# Phi_dot Phi + Phi Phi_dot = phi phi_dot^T + phi_dot phi^T - 2 (phi . phi_dot) I (no matrix products).
_jit = nb.njit(cache=True, fastmath=False, nogil=True)


@_jit
def _beta(theta: float) -> tuple[float, float]:
    """beta(theta) of J_l^{-1} = I - phi^/2 + beta phi^2, and d beta / d theta divided by theta."""
    if theta < _SERIES_ANGLE_RAD:
        t2 = theta * theta
        beta = 1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0 + t2**3 / 1209600.0
        dbeta_over_theta = 1.0 / 360.0 + t2 / 7560.0 + t2 * t2 / 201600.0
        return beta, dbeta_over_theta
    half = 0.5 * theta
    cot_half = math.cos(half) / math.sin(half)
    beta = 1.0 / theta**2 - cot_half / (2.0 * theta)
    dbeta = -2.0 / theta**3 + cot_half / (2.0 * theta**2) + 1.0 / (4.0 * theta * math.sin(half) ** 2)
    return beta, dbeta / theta


@_jit
def _hat_entry(v: Array, i: int, j: int) -> float:
    """(v^)_ij of the skew matrix [[0, -v2, v1], [v2, 0, -v0], [-v1, v0, 0]]."""
    if i == j:
        return 0.0
    k = 3 - i - j
    sign = 1.0 if (i - j) % 3 == 1 else -1.0
    return sign * v[k]


@_jit
def rotvec_jacobian_inverse(phi: Array) -> Array:
    """J_l^{-1}(phi): maps the angular velocity (base axes) to phi_dot for phi = log(R R_d^T)."""
    sq = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]
    beta, _ = _beta(math.sqrt(sq))
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            out[i, j] = -0.5 * _hat_entry(phi, i, j) + beta * (phi[i] * phi[j] - (sq if i == j else 0.0))
        out[i, i] += 1.0
    return out


@_jit
def rotvec_jacobian_inverse_dot(phi: Array, phi_dot: Array) -> Array:
    """d/dt J_l^{-1}(phi(t)) along phi_dot."""
    sq = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]
    dot = phi[0] * phi_dot[0] + phi[1] * phi_dot[1] + phi[2] * phi_dot[2]
    beta, dbeta_over_theta = _beta(math.sqrt(sq))
    beta_dot = dbeta_over_theta * dot  # d beta/d theta * (phi . phi_dot / theta)
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            diag = 1.0 if i == j else 0.0
            out[i, j] = (
                -0.5 * _hat_entry(phi_dot, i, j)
                + beta_dot * (phi[i] * phi[j] - sq * diag)
                + beta * (phi[i] * phi_dot[j] + phi_dot[i] * phi[j] - 2.0 * dot * diag)
            )
    return out


@_jit
def _analytic_terms(
    phi: Array, J: Array, qd: Array, omega: Array, Jdot_qdot: Array
) -> tuple[Array, Array, Array, Array]:
    """E, J_A = E J, e_dot = J_A qdot and dJ_A/dt qdot (module docstring)."""
    n = J.shape[1]
    Jinv = rotvec_jacobian_inverse(phi)
    E = np.eye(6)
    E[3:, 3:] = Jinv
    J_A = np.empty((6, n))
    J_A[:3, :] = J[:3, :]
    for i in range(3):
        for k in range(n):
            J_A[3 + i, k] = Jinv[i, 0] * J[3, k] + Jinv[i, 1] * J[4, k] + Jinv[i, 2] * J[5, k]
    error_dot = np.zeros(6)
    for i in range(6):
        for k in range(n):
            error_dot[i] += J_A[i, k] * qd[k]
    dJinv = rotvec_jacobian_inverse_dot(phi, error_dot[3:])
    JAdot_qdot = np.empty(6)
    JAdot_qdot[:3] = Jdot_qdot[:3]
    for i in range(3):
        JAdot_qdot[3 + i] = (
            Jinv[i, 0] * Jdot_qdot[3] + Jinv[i, 1] * Jdot_qdot[4] + Jinv[i, 2] * Jdot_qdot[5]
            + dJinv[i, 0] * omega[0] + dJinv[i, 1] * omega[1] + dJinv[i, 2] * omega[2]
        )  # fmt: skip
    return E, J_A, error_dot, JAdot_qdot


@_jit
def wrench_to_analytic_in(E: Array, wrench: Array) -> Array:
    """w_A = E^{-T} w = [f ; J_l^T tau], solving the 3x3 block E[3:, 3:]^T x = tau by cofactors."""
    a = E[3:, 3:].T.copy()
    c00 = a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1]
    c01 = a[1, 2] * a[2, 0] - a[1, 0] * a[2, 2]
    c02 = a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]
    det = a[0, 0] * c00 + a[0, 1] * c01 + a[0, 2] * c02
    inv = np.empty((3, 3))
    inv[0, 0], inv[1, 0], inv[2, 0] = c00 / det, c01 / det, c02 / det
    inv[0, 1] = (a[0, 2] * a[2, 1] - a[0, 1] * a[2, 2]) / det
    inv[1, 1] = (a[0, 0] * a[2, 2] - a[0, 2] * a[2, 0]) / det
    inv[2, 1] = (a[0, 1] * a[2, 0] - a[0, 0] * a[2, 1]) / det
    inv[0, 2] = (a[0, 1] * a[1, 2] - a[0, 2] * a[1, 1]) / det
    inv[1, 2] = (a[0, 2] * a[1, 0] - a[0, 0] * a[1, 2]) / det
    inv[2, 2] = (a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]) / det
    out = np.empty(6)
    out[:3] = wrench[:3]
    for i in range(3):
        out[3 + i] = inv[i, 0] * wrench[3] + inv[i, 1] * wrench[4] + inv[i, 2] * wrench[5]
    return out


@_jit
def wrench_from_analytic_in(E: Array, wrench_analytic: Array) -> Array:
    """w = E^T w_A."""
    out = np.empty(6)
    for i in range(6):
        acc = 0.0
        for k in range(6):
            acc += E[k, i] * wrench_analytic[k]
        out[i] = acc
    return out


def pose_error(T_base_tip: Array, T_base_target: Array) -> Array:
    """e = [p - p_d ; log(R R_d^T)] [m, rad] (module docstring); e = -x~ of eq. (22)."""
    R_err = T_base_tip[:3, :3] @ T_base_target[:3, :3].T
    return np.concatenate((T_base_tip[:3, 3] - T_base_target[:3, 3], pin.log3(R_err)))


def wrench_body_from_world(T_base_tip: Array, wrench_tip_world: Array) -> Array:
    """Re-express a tip wrench from base axes to tip axes (CRTK ``body/servo_cf``)."""
    R_tip_base = T_base_tip[:3, :3].T
    return np.concatenate((R_tip_base @ wrench_tip_world[:3], R_tip_base @ wrench_tip_world[3:]))


@dataclass(frozen=True)
class MtmTipState:
    """Forward kinematics evaluated at (q, qdot): proves FK ran for these joints."""

    q_mtm: Array  # [rad], (7,)
    qd_mtm: Array  # [rad/s], (7,)
    T_base_tip: Array  # (4, 4)
    J_tip: Array  # geometric Jacobian, LOCAL_WORLD_ALIGNED, (6, 7)
    twist_tip: Array  # [m/s, rad/s], J qdot
    Jdot_qdot_tip: Array  # [m/s^2, rad/s^2], classical tip acceleration at qddot = 0, i.e. dJ/dt qdot


@dataclass(frozen=True)
class AnalyticTipState:
    """Pose error, its rate and the analytical Jacobian with respect to one target (eqs. 21–22)."""

    error: Array  # e = [p - p_d ; phi] [m, rad]
    error_dot: Array  # J_A qdot [m/s, rad/s]
    J_A: Array  # (6, 7)
    JAdot_qdot: Array  # dJ_A/dt qdot (6,)
    E: Array  # blockdiag(I, J_l^{-1}(phi)), J_A = E J

    def wrench_to_analytic(self, wrench_tip_world: Array) -> Array:
        """w_h -> w_h,A = E^{-T} w_h."""
        return wrench_to_analytic_in(self.E, np.asarray(wrench_tip_world, dtype=float))

    def wrench_from_analytic(self, wrench_analytic: Array) -> Array:
        """w_h,A -> w_h = E^T w_h,A."""
        return wrench_from_analytic_in(self.E, np.asarray(wrench_analytic, dtype=float))


class MtmKinematics:
    """Tip kinematics of an MTM Pinocchio model (:func:`app.models.build_mtm_model`)."""

    def __init__(self, model: pin.Model, *, frame: str = TIP_FRAME) -> None:
        if not model.existFrame(frame):
            raise NeedleGuideError(f"MTM model '{model.name}' has no frame '{frame}'")
        self.model = model
        self.data = model.createData()
        self.frame_id = model.getFrameId(frame)

    def _check(self, q: ArrayLike, name: str) -> Array:
        arr = np.asarray(q, dtype=float)
        if arr.shape != (self.model.nq,):
            raise NeedleGuideError(f"{name} must have shape ({self.model.nq},), got {arr.shape}")
        return arr

    def tip_pose(self, q_mtm: ArrayLike) -> Array:
        """T_base_tip (4x4) at q_mtm [rad]."""
        q = self._check(q_mtm, "q_mtm")
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.frame_id].homogeneous.copy()

    def jacobian(self, q_mtm: ArrayLike) -> Array:
        """Geometric Jacobian of the tip, LOCAL_WORLD_ALIGNED (6x7)."""
        q = self._check(q_mtm, "q_mtm")
        return pin.computeFrameJacobian(self.model, self.data, q, self.frame_id, pin.LOCAL_WORLD_ALIGNED).copy()

    def tip_state(self, q_mtm: ArrayLike, qd_mtm: ArrayLike) -> MtmTipState:
        """Pose, Jacobian, twist and dJ/dt qdot in one pass."""
        q = self._check(q_mtm, "q_mtm")
        qd = self._check(qd_mtm, "qd_mtm")
        model, data, fid = self.model, self.data, self.frame_id
        pin.forwardKinematics(model, data, q, qd, np.zeros(model.nv))
        pin.updateFramePlacements(model, data)
        J = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)
        acc = pin.getFrameClassicalAcceleration(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
        return MtmTipState(
            q_mtm=q.copy(),
            qd_mtm=qd.copy(),
            T_base_tip=data.oMf[fid].homogeneous.copy(),
            J_tip=J.copy(),
            twist_tip=J @ qd,
            Jdot_qdot_tip=acc.vector.copy(),
        )

    def tip_pose_twist(self, q_mtm: ArrayLike, qd_mtm: ArrayLike) -> tuple[Array, Array]:
        """T_base_tip (4x4) and the tip twist J qdot [m/s, rad/s] (base axes), without the Jacobian and the
        acceleration :meth:`tip_state` also computes (the simulator's per-period need)."""
        q = self._check(q_mtm, "q_mtm")
        qd = self._check(qd_mtm, "qd_mtm")
        model, data, fid = self.model, self.data, self.frame_id
        pin.forwardKinematics(model, data, q, qd)
        placement = pin.updateFramePlacement(model, data, fid)
        twist = pin.getFrameVelocity(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
        return placement.homogeneous.copy(), twist.vector.copy()

    def analytic_state(self, tip: MtmTipState, T_base_target: Array) -> AnalyticTipState:
        """e, e_dot, J_A and dJ_A/dt qdot for the representation of the module docstring."""
        error = pose_error(tip.T_base_tip, T_base_target)
        E, J_A, error_dot, JAdot_qdot = _analytic_terms(
            error[3:], tip.J_tip, tip.qd_mtm, tip.twist_tip[3:], tip.Jdot_qdot_tip
        )
        return AnalyticTipState(error=error, error_dot=error_dot, J_A=J_A, JAdot_qdot=JAdot_qdot, E=E)
