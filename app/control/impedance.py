"""Inverse-dynamics Cartesian impedance of eqs. (20)–(21), rendering eq. (22) on the MTM.

Sign convention. w_h is the wrench the operator's hand applies to the MTM tip (LOCAL_WORLD_ALIGNED,
:mod:`app.kinematics.mtm`), so the plant is M q'' + C q' + B q' + g = tau + J^T w_h (eq. 19 with the
hand made explicit). With e = x - x_d = -x~ (rotation-vector orientation error) the law is

    tau = M v + C q' + B q' + g - J^T w_h                                          (eq. 20)
    v   = J_A^# (a_A - J_A' q') + N v_0,   a_A = M_m^{-1} (w_g,A + w_h,A)         (eq. 21)
    w_g,A = -(K_p e + K_d e') = K_p x~ + K_d x~'                                   (guidance, analytic)

which gives q'' = v, e'' = a_A, i.e. M_m e'' + K_d e' + K_p e = w_h,A: eq. (22) written for e
(the paper's w_h is the reaction on the hand, hence its sign). Table I's x_d' = x_d'' = 0: the target is
held constant between updates. Differences from the paper's text: the viscous friction B q' of eq.
(19) is compensated (the controller's model knows B_m; without it eq. (22) holds only approximately),
and the guidance wrench may be replaced by its safety-filtered value (:mod:`app.control.safety`).

Redundancy. The MTM has 7 joints for a 6-D task. J_A^# is the Moore–Penrose pseudo-inverse, damped
only when the smallest singular value falls below a threshold (variable damping), and N = I - J_A^# J_A
projects a joint-space posture spring and damper v_0 = k_0 (q_rest - q) - d_0 q' into the null space,
so self-motion is damped without touching the task dynamics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from app.control.errors import InvalidGuidanceInput
from app.control.gains import ImpedanceGains
from app.kinematics.mtm import AnalyticTipState, MtmKinematics, MtmTipState, wrench_to_analytic_in
from app.kinematics.se3 import Array

__all__ = ["CartesianImpedance", "ImpedanceStep", "NullSpaceGains", "damped_pseudo_inverse", "smallest_eigenvalue"]


@dataclass(frozen=True)
class NullSpaceGains:
    """Joint-space posture spring k_0 [1/s²] and damper d_0 [1/s] acting in the null space of J_A."""

    stiffness_1_per_s2: float = 4.0
    damping_1_per_s: float = 4.0


_jit = nb.njit(cache=True, fastmath=False, nogil=True)
_JACOBI_SWEEPS = 60  # cyclic Jacobi converges quadratically: a 6x6 takes 5-8 sweeps; this only bounds it


@_jit
def smallest_eigenvalue(A_in: Array) -> float:
    """Smallest eigenvalue of a symmetric matrix by cyclic Jacobi rotations (accurate for small n)."""
    A = A_in.copy()
    n = A.shape[0]
    scale = 0.0
    for i in range(n):
        for j in range(n):
            scale += A[i, j] * A[i, j]
    for _ in range(_JACOBI_SWEEPS):
        off = 0.0
        for p in range(n):
            for q in range(p + 1, n):
                off += A[p, q] * A[p, q]
        if off <= 1e-36 * scale:
            break
        for p in range(n):
            for q in range(p + 1, n):
                apq = A[p, q]
                if apq == 0.0:
                    continue
                theta = (A[q, q] - A[p, p]) / (2.0 * apq)
                t = 1.0 / (abs(theta) + math.sqrt(theta * theta + 1.0))
                if theta < 0.0:
                    t = -t
                c = 1.0 / math.sqrt(t * t + 1.0)
                s = t * c
                for k in range(n):  # A P
                    akp, akq = A[k, p], A[k, q]
                    A[k, p] = c * akp - s * akq
                    A[k, q] = s * akp + c * akq
                for k in range(n):  # P^T (A P)
                    apk, aqk = A[p, k], A[q, k]
                    A[p, k] = c * apk - s * aqk
                    A[q, k] = s * apk + c * aqk
                A[p, q] = 0.0
                A[q, p] = 0.0
    lowest = A[0, 0]
    for i in range(1, n):
        lowest = min(lowest, A[i, i])
    return lowest


@_jit
def damped_pseudo_inverse(J: Array, singular_value_threshold: float, max_damping: float) -> Array:
    """J^T (J J^T + lambda² I)^{-1} with lambda² = max_damping² (1 - (s_min/s_0)²) when s_min < s_0, else 0.

    s_min² is the smallest eigenvalue of J J^T (Jacobi), the inverse a Cholesky solve (J J^T + lambda² I is
    positive definite wherever the formula is used)."""
    m, n = J.shape
    A = np.zeros((m, m))
    for i in range(m):
        for j in range(i, m):
            acc = 0.0
            for k in range(n):
                acc += J[i, k] * J[j, k]
            A[i, j] = acc
            A[j, i] = acc
    s_min = math.sqrt(max(smallest_eigenvalue(A), 0.0))
    if s_min < singular_value_threshold:  # undamped, adding 0 I would change no bit: skipped
        damping = max_damping**2 * (1.0 - (s_min / singular_value_threshold) ** 2)
        for i in range(m):
            A[i, i] += damping
    L = np.zeros((m, m))  # A = L L^T
    for j in range(m):
        d = A[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        L[j, j] = math.sqrt(d)
        for i in range(j + 1, m):
            acc = A[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            L[i, j] = acc / L[j, j]
    out = np.empty((n, m))  # (A^{-1} J)^T, a column of J at a time
    y = np.empty(m)
    for c in range(n):
        for i in range(m):
            acc = J[i, c]
            for k in range(i):
                acc -= L[i, k] * y[k]
            y[i] = acc / L[i, i]
        for i in range(m - 1, -1, -1):
            acc = y[i]
            for k in range(i + 1, m):
                acc -= L[k, i] * out[c, k]
            out[c, i] = acc / L[i, i]
    return out


@_jit
def _matvec(A: Array, x: Array) -> Array:
    out = np.zeros(A.shape[0])
    for i in range(A.shape[0]):
        for k in range(A.shape[1]):
            out[i] += A[i, k] * x[k]
    return out


@_jit
def _eq20_efforts(
    J_A: Array, JAdot_qdot: Array, E: Array, J_tip: Array, w_g_A: Array, w_h: Array, mass: Array,
    q: Array, qd: Array, q_rest: Array, k0: float, d0: float, s_threshold: float, max_damping: float,
    M_upper: Array, nle: Array, friction: Array,
) -> Array:  # fmt: skip
    """tau of eq. (20) with v of eq. (21) and the null-space posture term (module docstring)."""
    w_h_A = wrench_to_analytic_in(E, w_h)
    P = damped_pseudo_inverse(J_A, s_threshold, max_damping)
    n = J_A.shape[1]
    r = np.empty(6)
    for i in range(6):
        r[i] = (w_g_A[i] + w_h_A[i]) / mass[i] - JAdot_qdot[i]
    v = _matvec(P, r)
    v0 = np.empty(n)
    for k in range(n):
        v0[k] = k0 * (q_rest[k] - q[k]) - d0 * qd[k]
    back = _matvec(P, _matvec(J_A, v0))
    for k in range(n):
        v[k] += v0[k] - back[k]
    tau = np.empty(n)
    for i in range(n):
        acc = nle[i] + friction[i] * qd[i]
        for k in range(n):
            acc += (M_upper[i, k] if k >= i else M_upper[k, i]) * v[k]  # crba fills only the upper triangle
        for k in range(6):
            acc -= J_tip[k, i] * w_h[k]
        tau[i] = acc
    return tau


@dataclass(frozen=True)
class ImpedanceStep:
    """One evaluation of the law: the analytic state and the wrenches and efforts it produced."""

    analytic: AnalyticTipState
    tip: MtmTipState
    wrench_guidance_world: Array  # K_p x~ + K_d x~' mapped to the tip wrench (base axes) [N, N·m]
    efforts_mtm_Nm: Array | None  # eq. (20) joint efforts, None when only the wrench was asked for


class CartesianImpedance:
    """Eqs. (20)–(21) on a controller model of the MTM (which may differ from the true arm)."""

    def __init__(
        self,
        model: pin.Model,
        *,
        gains: ImpedanceGains | None = None,
        null_space: NullSpaceGains | None = None,
        q_rest_mtm: ArrayLike | None = None,
        compensate_friction: bool = True,
        singular_value_threshold: float = 0.02,
        max_damping: float = 0.05,
    ) -> None:
        self.model = model
        self.data = model.createData()
        self.kinematics = MtmKinematics(model)
        self.gains = gains if gains is not None else ImpedanceGains()
        self.null_space = null_space if null_space is not None else NullSpaceGains()
        self.q_rest_mtm = None if q_rest_mtm is None else np.asarray(q_rest_mtm, dtype=float).copy()
        self.friction = np.asarray(model.damping, dtype=float).copy() if compensate_friction else np.zeros(model.nv)
        self.singular_value_threshold = singular_value_threshold
        self.max_damping = max_damping

    def evaluate(
        self, q_mtm: ArrayLike, qd_mtm: ArrayLike, T_base_target: Array
    ) -> tuple[MtmTipState, AnalyticTipState]:
        T = np.asarray(T_base_target, dtype=float)
        if T.shape != (4, 4):
            raise InvalidGuidanceInput(f"T_base_target must be a 4x4 transform, got shape {T.shape}")
        tip = self.kinematics.tip_state(q_mtm, qd_mtm)
        return tip, self.kinematics.analytic_state(tip, T)

    def spring_damper_wrench_analytic(self, analytic: AnalyticTipState) -> Array:
        """w_g,A = K_p x~ + K_d x~' = -(K_p e + K_d e')."""
        return -(self.gains.stiffness * analytic.error + self.gains.damping * analytic.error_dot)

    def guidance_wrench(self, q_mtm: ArrayLike, qd_mtm: ArrayLike, T_base_target: Array) -> ImpedanceStep:
        """Output mode 2 (``body/servo_cf``): only the spring–damper wrench, for an arm that compensates
        its own gravity. Returned in base axes; use :func:`app.kinematics.mtm.wrench_body_from_world`."""
        tip, analytic = self.evaluate(q_mtm, qd_mtm, T_base_target)
        wrench = analytic.wrench_from_analytic(self.spring_damper_wrench_analytic(analytic))
        return ImpedanceStep(analytic=analytic, tip=tip, wrench_guidance_world=wrench, efforts_mtm_Nm=None)

    def joint_efforts(
        self,
        q_mtm: ArrayLike,
        qd_mtm: ArrayLike,
        T_base_target: Array,
        *,
        wrench_guidance_world: Array | None = None,
        wrench_hand_world: Array | None = None,
        evaluated: ImpedanceStep | None = None,
    ) -> ImpedanceStep:
        """Output mode 1 (``servo_jf``): eq. (20) efforts [N·m].

        ``wrench_guidance_world`` replaces the law's own K_p x~ + K_d x~' (e.g. after the safety
        filter); ``wrench_hand_world`` is the measured or estimated operator wrench (zero if None).
        ``evaluated``: the step :meth:`guidance_wrench` already computed at the same q, qd and target,
        whose kinematics are reused (the guidance loop's hot path evaluates them once per period).
        """
        if evaluated is not None:
            tip, analytic = evaluated.tip, evaluated.analytic
        else:
            tip, analytic = self.evaluate(q_mtm, qd_mtm, T_base_target)
        q, qd = tip.q_mtm, tip.qd_mtm
        if wrench_guidance_world is None:
            w_g_A = self.spring_damper_wrench_analytic(analytic)
            w_g = analytic.wrench_from_analytic(w_g_A)
        else:
            w_g = np.asarray(wrench_guidance_world, dtype=float)
            w_g_A = analytic.wrench_to_analytic(w_g)
        w_h = np.zeros(6) if wrench_hand_world is None else np.asarray(wrench_hand_world, dtype=float)
        q_rest = q if self.q_rest_mtm is None else self.q_rest_mtm
        M = pin.crba(self.model, self.data, q)  # upper triangle
        nle = pin.nonLinearEffects(self.model, self.data, q, qd)  # C q' + g
        tau = _eq20_efforts(
            analytic.J_A, analytic.JAdot_qdot, analytic.E, tip.J_tip, w_g_A, w_h, self.gains.mass, q, qd, q_rest,
            self.null_space.stiffness_1_per_s2, self.null_space.damping_1_per_s, self.singular_value_threshold,
            self.max_damping, M, nle, self.friction,
        )  # fmt: skip
        return ImpedanceStep(analytic=analytic, tip=tip, wrench_guidance_world=w_g, efforts_mtm_Nm=tau)

    def gravity_efforts(self, q_mtm: ArrayLike) -> Array:
        """g(q) of the controller's model: what a guidance-free (zero-force) command sends in mode 1."""
        return pin.computeGeneralizedGravity(self.model, self.data, np.asarray(q_mtm, dtype=float)).copy()
