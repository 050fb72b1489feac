"""The simulated 7-DoF MTM: eq. (19) integrated with Pinocchio's forward dynamics (ABA).

    M(q) q'' + C(q, q') q' + B q' + g(q) = tau_cmd + J(q)^T w_h

The "true" arm's masses and inertias are the description's scaled by (1 + model_error) and its
friction B likewise, so a controller built on the nominal model sees an identification error. With
``gravity_error=False`` the true gravity load stays the nominal one (only inertia and friction differ).

Integration: classical RK4 over each 1 ms period with tau_cmd and J^T w_h held (zero-order hold, as
a digital amplifier does); friction, Coriolis and gravity are evaluated at every stage.

Joint limits are hard stops: after each step a joint beyond a limit is put back on it and its
velocity into the stop is removed by a plastic impulse (an inelastic stop); every new contact is reported as a
:class:`JointLimitEvent` (in the step's report and in ``limit_events``).

Hold mode, like the dVRK's hardware watchdog: efforts are held from the last command; when none has
arrived for longer than ``hold_timeout_s`` (30 ms) the plant latches its position and holds it with
its own computed-torque joint PD on the true model (natural frequency ``hold_frequency_rad_s``,
critically damped), ignoring the stale command. The next command releases the hold.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from app.errors import NeedleGuideError
from app.kinematics.se3 import Array
from app.models import TIP_FRAME, MtmDescription, build_mtm_model

__all__ = ["HOLD_TIMEOUT_S", "PLANT_PERIOD_S", "JointLimitEvent", "MtmPlant", "PlantStep"]

PLANT_PERIOD_S = 1e-3  # 1 kHz
HOLD_TIMEOUT_S = 0.030  # dVRK hardware watchdog


@dataclass(frozen=True)
class JointLimitEvent:
    t_s: float
    joint_index: int
    joint_name: str
    side: str  # "lower" | "upper"
    q_rad: float


@dataclass(frozen=True)
class PlantStep:
    t_s: float
    limit_events: tuple[JointLimitEvent, ...]
    in_hold: bool


class MtmPlant:
    """One simulated MTM (right or left, from its description)."""

    def __init__(
        self,
        desc: MtmDescription,
        *,
        q0_mtm: ArrayLike,
        qd0_mtm: ArrayLike | None = None,
        model_error: float = 0.0,
        dt_s: float = PLANT_PERIOD_S,
        hold_timeout_s: float = HOLD_TIMEOUT_S,
        hold_frequency_rad_s: float = 30.0,
        gravity_error: bool = True,
    ) -> None:
        if not (-0.9 < model_error < 10.0):
            raise NeedleGuideError(f"model_error must be in (-0.9, 10), got {model_error!r}")
        self.model = build_mtm_model(desc, inertia_scale=1.0 + model_error)
        self.model.damping = np.asarray(self.model.damping, dtype=float) * (1.0 + model_error)
        self._damping = np.array(self.model.damping, dtype=float)  # the property converts on every read
        self.data = self.model.createData()
        # Without gravity error the true arm's gravity load is the nominal model's (gravity identified
        # separately, as the dVRK's gravity-compensation calibration does): only inertia and friction differ.
        self._nominal = None if gravity_error or model_error == 0.0 else build_mtm_model(desc)
        self._nominal_data = None if self._nominal is None else self._nominal.createData()
        self.tip_id = self.model.getFrameId(TIP_FRAME)
        self.joint_names = [j.name for j in desc.joints]
        self.lower = np.asarray(self.model.lowerPositionLimit, dtype=float).copy()
        self.upper = np.asarray(self.model.upperPositionLimit, dtype=float).copy()
        self.dt_s = dt_s
        self.hold_timeout_s = hold_timeout_s
        self.hold_frequency_rad_s = hold_frequency_rad_s
        q0 = np.asarray(q0_mtm, dtype=float)
        if q0.shape != (7,) or np.any(q0 < self.lower) or np.any(q0 > self.upper):
            raise NeedleGuideError("q0_mtm must be 7 joint angles [rad] inside the joint limits")
        self.q_mtm = q0.copy()
        self.qd_mtm = np.zeros(7) if qd0_mtm is None else np.asarray(qd0_mtm, dtype=float).copy()
        self.t_s = 0.0
        self._tau_cmd = np.zeros(7)
        self._last_command_s = 0.0  # the arm starts as if just commanded
        self._q_hold: Array | None = None
        self.at_limit = np.zeros(7, dtype=bool)
        self._near_stop = False  # some joint was on a stop after the last step (at_limit.any())
        self.limit_events: list[JointLimitEvent] = []

    @property
    def in_hold(self) -> bool:
        return self._q_hold is not None

    def command_efforts(self, tau_mtm_Nm: ArrayLike) -> None:
        """``servo_jf``: joint efforts [N·m] held until the next command; releases a hold."""
        tau = np.asarray(tau_mtm_Nm, dtype=float)
        if tau.shape != (7,) or not np.isfinite(tau).all():
            raise NeedleGuideError("tau_mtm_Nm must be 7 finite joint efforts [N·m]")
        self._tau_cmd = tau.copy()
        self._last_command_s = self.t_s
        self._q_hold = None

    def elapse(self, seconds: float) -> None:
        """Wall time passed without physics steps (the simulator fell behind, or was frozen): the held command
        ages by ``seconds``, so the hold watchdog counts the time a real arm's would have."""
        if math.isfinite(seconds) and seconds > 0.0:
            self._last_command_s -= seconds

    def command_wrench(self, wrench_tip_world: ArrayLike) -> None:
        """``servo_cf`` on a dVRK that compensates its own gravity: tau = g_true(q) + J^T w."""
        w = np.asarray(wrench_tip_world, dtype=float)
        if w.shape != (6,) or not np.all(np.isfinite(w)):
            raise NeedleGuideError("wrench_tip_world must be 6 finite numbers [N, N·m]")
        J = self.tip_jacobian()
        g = pin.computeGeneralizedGravity(self.model, self.data, self.q_mtm)
        self.command_efforts(g + J.T @ w)

    def tip_jacobian(self) -> Array:
        return pin.computeFrameJacobian(self.model, self.data, self.q_mtm, self.tip_id, pin.LOCAL_WORLD_ALIGNED).copy()

    def tip_twist(self) -> Array:
        return self.tip_jacobian() @ self.qd_mtm

    def _hold_efforts(self, q: Array, qd: Array, q_hold: Array) -> Array:
        w = self.hold_frequency_rad_s
        M = pin.crba(self.model, self.data, q)
        M = np.triu(M) + np.triu(M, 1).T
        qdd_ref = w * w * (q_hold - q) - 2.0 * w * qd
        return M @ qdd_ref + pin.nonLinearEffects(self.model, self.data, q, qd) + self._damping * qd

    def _qdd(self, q: Array, qd: Array, tau: Array) -> Array:
        tau_net = tau - self._damping * qd
        if self._nominal is not None:
            g_true = pin.computeGeneralizedGravity(self.model, self.data, q)
            tau_net = tau_net + g_true - pin.computeGeneralizedGravity(self._nominal, self._nominal_data, q)
        return pin.aba(self.model, self.data, q, qd, tau_net).copy()

    def step(self, wrench_hand_world: ArrayLike | None = None) -> PlantStep:
        """Advance one period under the held command and the operator's tip wrench w_h [N, N·m]."""
        if self._q_hold is None and self.t_s - self._last_command_s > self.hold_timeout_s + 1e-12:
            self._q_hold = self.q_mtm.copy()
        q, qd, dt = self.q_mtm, self.qd_mtm, self.dt_s
        tau = self._tau_cmd if self._q_hold is None else self._hold_efforts(q, qd, self._q_hold)
        if wrench_hand_world is not None:
            w_h = np.asarray(wrench_hand_world, dtype=float)
            if w_h.any():  # J^T 0 adds exact zeros: no Jacobian for a hand that is not there
                tau = tau + self.tip_jacobian().T @ w_h
        # Stage i's velocity is k_iq itself, so each is computed once (the same numbers as written out).
        k1q, k1v = qd, self._qdd(q, qd, tau)
        k2q = qd + 0.5 * dt * k1v
        k2v = self._qdd(q + 0.5 * dt * k1q, k2q, tau)
        k3q = qd + 0.5 * dt * k2v
        k3v = self._qdd(q + 0.5 * dt * k2q, k3q, tau)
        k4q = qd + dt * k3v
        k4v = self._qdd(q + dt * k3q, k4q, tau)
        q_new = q + dt / 6.0 * (k1q + 2.0 * k2q + 2.0 * k3q + k4q)
        qd_new = qd + dt / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
        self.t_s += dt
        events = self._stop_at_limits(q_new, qd_new)
        self.q_mtm, self.qd_mtm = q_new, qd_new
        return PlantStep(t_s=self.t_s, limit_events=events, in_hold=self.in_hold)

    def _stop_at_limits(self, q: Array, qd: Array) -> tuple[JointLimitEvent, ...]:
        """Clamp in place; remove the velocity into the stops; report new contacts.

        The velocity into a stop is removed by a plastic impulse at the stop, qd+ = qd - M^-1 S^T lambda
        with S qd+ = 0 (S selects the stopped joints): the other joints keep their momentum and kinetic
        energy can only fall (zeroing one joint's velocity alone can add energy through the couplings).
        """
        if not self._near_stop and (q > self.lower).all() and (q < self.upper).all():
            return ()  # strictly inside every stop, as before: the rest of this finds nothing to do
        events = []
        below, above = q < self.lower, q > self.upper
        for i in np.flatnonzero(below | above):
            q[i] = self.lower[i] if below[i] else self.upper[i]
            if not self.at_limit[i]:
                side = "lower" if below[i] else "upper"
                events.append(JointLimitEvent(self.t_s, int(i), self.joint_names[i], side, float(q[i])))
        stopped = np.zeros(7, dtype=bool)
        for _ in range(7):  # an impulse can push another clamped joint into its stop
            into = ((q <= self.lower) & (qd < 0.0)) | ((q >= self.upper) & (qd > 0.0))
            if not into.any():
                break
            stopped |= into
            idx = np.flatnonzero(stopped)
            M = pin.crba(self.model, self.data, q)
            M = np.triu(M) + np.triu(M, 1).T
            Minv_S = np.linalg.solve(M, np.eye(7)[:, idx])
            impulse = np.linalg.solve(Minv_S[idx, :], qd[idx])
            qd -= Minv_S @ impulse
            qd[idx] = 0.0  # exact after the solve, up to round-off
        on_lower = (q <= self.lower) & (qd <= 0.0)
        on_upper = (q >= self.upper) & (qd >= 0.0)
        self.at_limit = on_lower | on_upper
        self._near_stop = bool(self.at_limit.any())
        self.limit_events.extend(events)
        return tuple(events)
