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

from dataclasses import dataclass
from functools import cache

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from app.control.errors import InvalidGuidanceInput
from app.control.gains import ImpedanceGains
from app.kinematics.mtm import AnalyticTipState, MtmKinematics, MtmTipState
from app.kinematics.se3 import Array

__all__ = ["CartesianImpedance", "ImpedanceStep", "NullSpaceGains", "damped_pseudo_inverse", "symmetric_from_upper"]


@dataclass(frozen=True)
class NullSpaceGains:
    """Joint-space posture spring k_0 [1/s²] and damper d_0 [1/s] acting in the null space of J_A."""

    stiffness_1_per_s2: float = 4.0
    damping_1_per_s: float = 4.0


def damped_pseudo_inverse(J: Array, *, singular_value_threshold: float, max_damping: float) -> Array:
    """J^T (J J^T + lambda² I)^{-1} with lambda² = max_damping² (1 - (s_min/s_0)²) when s_min < s_0, else 0."""
    s_min = float(np.linalg.svd(J, compute_uv=False)[-1])
    JJt = J @ J.T
    if s_min < singular_value_threshold:  # undamped, adding 0 I would change no bit: skipped
        JJt = JJt + max_damping**2 * (1.0 - (s_min / singular_value_threshold) ** 2) * np.eye(J.shape[0])
    return J.T @ np.linalg.inv(JJt)


def symmetric_from_upper(M: Array) -> Array:
    """The symmetric matrix of M's upper triangle (Pinocchio's crba fills only that), in place."""
    lower = _strictly_lower(M.shape[0])
    M[lower] = M.T[lower]
    return M


@cache
def _strictly_lower(n: int) -> tuple[Array, Array]:
    return np.tril_indices(n, -1)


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
        a_A = (w_g_A + analytic.wrench_to_analytic(w_h)) / self.gains.mass
        J_pinv = damped_pseudo_inverse(
            analytic.J_A, singular_value_threshold=self.singular_value_threshold, max_damping=self.max_damping
        )
        v = J_pinv @ (a_A - analytic.JAdot_qdot)
        q_rest = q if self.q_rest_mtm is None else self.q_rest_mtm
        v0 = self.null_space.stiffness_1_per_s2 * (q_rest - q) - self.null_space.damping_1_per_s * qd
        v += v0 - J_pinv @ (analytic.J_A @ v0)
        M = symmetric_from_upper(pin.crba(self.model, self.data, q))
        nle = pin.nonLinearEffects(self.model, self.data, q, qd)  # C q' + g
        tau = M @ v + nle + self.friction * qd - tip.J_tip.T @ w_h
        return ImpedanceStep(analytic=analytic, tip=tip, wrench_guidance_world=w_g, efforts_mtm_Nm=tau)

    def gravity_efforts(self, q_mtm: ArrayLike) -> Array:
        """g(q) of the controller's model: what a guidance-free (zero-force) command sends in mode 1."""
        return pin.computeGeneralizedGravity(self.model, self.data, np.asarray(q_mtm, dtype=float)).copy()
