"""A simulated surgeon's hand on the MTM, for headless episodes and tests.

The hand intends a tip pose T_intended (its intended grasp z_intended mapped through the master–slave
mapping, eq. 18) and moves there from where it starts along a minimum-jerk reference (Flash and
Hogan's model of point-to-point reaching), position along the straight line and orientation along
the geodesic:

    s(t) = 10 tau^3 - 15 tau^4 + 6 tau^5,  tau = t / T_reach
    p_r(t) = p_0 + s (p_1 - p_0),          R_r(t) = exp(s log(R_1 R_0^T)) R_0

It is a spring–damper about that reference, so a force on the master (the guidance) displaces it:

    f_h   = K_h (p_r - p) + D_h (v_r - v)                      [N]
    tau_h = k_h log(R_r R^T) + d_h (omega_r - omega)            [N·m]   (rotation vector, base axes)

At rest, with a guidance spring K_p towards x*, the hand ends at (K_h x_intended + K_p x*) / (K_h + K_p):
the lower the hand's stiffness relative to the guidance, the closer to the optimum. The defaults model
a relaxed, cue-following grip (``HandParameters``); a firm grip (hundreds of N/m) would override the
cue. When the reference has arrived and the tip has slowed below the arrival speeds for a dwell time,
the hand pinches the gripper along its own minimum-jerk closure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from app.errors import NeedleGuideError, require_positive_fields
from app.kinematics.se3 import Array
from app.sim.clik import min_jerk_at

__all__ = ["HandAction", "HandParameters", "SimulatedOperator"]


@dataclass(frozen=True)
class HandParameters:
    """The hand's impedance, timing and gripper [SI units as named].

    Translation: K_h = 30 N/m, a relaxed grip that lets the cue lead (against Table I's K_p = 100 N/m
    the tip settles 30/130 of the way from the optimum back to the intention), near-critically damped
    (D_h = 13 N·s/m, zeta 0.97) on the 1.5 kg the guidance renders. Rotation: 0.04 N·m/rad, a loosely
    held gimbal, against the episode's 1 N·m/rad rotational guidance (:mod:`app.sim.episode`): the
    wrist ends 4 % of the way back. Reach: 2 s, a deliberate reach of a few cm at the master.
    """

    stiffness_N_per_m: float = 30.0
    damping_N_s_per_m: float = 13.0
    stiffness_Nm_per_rad: float = 0.04
    damping_Nm_s_per_rad: float = 0.014
    reach_duration_s: float = 2.0
    arrival_speed_m_per_s: float = 0.003
    arrival_angular_speed_rad_per_s: float = 0.03
    arrival_dwell_s: float = 0.1
    gripper_open_rad: float = math.radians(50.0)
    gripper_closed_rad: float = 0.0
    gripper_close_duration_s: float = 0.3
    give_up_after_s: float = 8.0  # the hand closes wherever it is if it has not settled by then

    def __post_init__(self) -> None:
        require_positive_fields(self, NeedleGuideError, what="hand parameter ", zero_allowed={"gripper_closed_rad"})


@dataclass(frozen=True)
class HandAction:
    wrench_hand_world: Array  # [N, N·m] on the MTM tip, base axes (w_h of eq. 22)
    gripper_rad: float
    arrived: bool  # settled at the end of the reach (the gripper is closing or closed)
    T_reference: Array  # the minimum-jerk reference pose now


class SimulatedOperator:
    """The hand of the module docstring. Call :meth:`act` once per period with the measured tip state."""

    def __init__(self, T_start: Array, T_intended: Array, params: HandParameters | None = None) -> None:
        self.params = params if params is not None else HandParameters()
        self.T_start = np.asarray(T_start, dtype=float).copy()
        self.T_intended = np.asarray(T_intended, dtype=float).copy()
        for name, T in (("T_start", self.T_start), ("T_intended", self.T_intended)):
            if T.shape != (4, 4) or not np.all(np.isfinite(T)):
                raise NeedleGuideError(f"{name} must be a finite 4x4 transform")
        self._rotvec = pin.log3(self.T_intended[:3, :3] @ self.T_start[:3, :3].T)  # base axes
        self._settled_since_s: float | None = None
        self._at_end: tuple[Array, Array] | None = None  # the reference once the reach has ended
        self.arrived_at_s: float | None = None

    def reference(self, t_s: float) -> tuple[Array, Array]:
        """Minimum-jerk reference pose and twist [m/s, rad/s] at t (constant once the reach has ended: computed
        once then; the simulator asks every 1 ms period, and this was a third of its step)."""
        if self._at_end is not None and t_s >= self.params.reach_duration_s:
            return self._at_end
        s, ds = min_jerk_at(t_s, self.params.reach_duration_s)
        T = np.eye(4)
        T[:3, 3] = self.T_start[:3, 3] + s * (self.T_intended[:3, 3] - self.T_start[:3, 3])
        T[:3, :3] = pin.exp3(s * self._rotvec) @ self.T_start[:3, :3]
        twist = np.concatenate(((self.T_intended[:3, 3] - self.T_start[:3, 3]) * ds, self._rotvec * ds))
        if t_s >= self.params.reach_duration_s:
            T.flags.writeable = twist.flags.writeable = False  # shared by every later call
            self._at_end = (T, twist)
        return T, twist

    def act(self, t_s: float, T_base_tip: Array, twist_tip: Array) -> HandAction:
        p = self.params
        T_ref, twist_ref = self.reference(t_s)
        force = p.stiffness_N_per_m * (T_ref[:3, 3] - T_base_tip[:3, 3]) + p.damping_N_s_per_m * (
            twist_ref[:3] - twist_tip[:3]
        )
        torque = p.stiffness_Nm_per_rad * pin.log3(T_ref[:3, :3] @ T_base_tip[:3, :3].T) + p.damping_Nm_s_per_rad * (
            twist_ref[3:] - twist_tip[3:]
        )
        self._update_arrival(t_s, twist_tip)
        return HandAction(np.concatenate((force, torque)), self.gripper(t_s), self.arrived_at_s is not None, T_ref)

    def _update_arrival(self, t_s: float, twist_tip: Array) -> None:
        p = self.params
        if self.arrived_at_s is not None:
            return
        slow = (
            float(np.linalg.norm(twist_tip[:3])) < p.arrival_speed_m_per_s
            and float(np.linalg.norm(twist_tip[3:])) < p.arrival_angular_speed_rad_per_s
        )
        if t_s >= p.reach_duration_s and slow:
            self._settled_since_s = t_s if self._settled_since_s is None else self._settled_since_s
            if t_s - self._settled_since_s >= p.arrival_dwell_s:
                self.arrived_at_s = t_s
        else:
            self._settled_since_s = None
        if self.arrived_at_s is None and t_s >= p.give_up_after_s:
            self.arrived_at_s = t_s

    def gripper(self, t_s: float) -> float:
        """Open until arrival, then a minimum-jerk pinch to closed."""
        p = self.params
        if self.arrived_at_s is None:
            return p.gripper_open_rad
        s, _ = min_jerk_at(t_s - self.arrived_at_s, p.gripper_close_duration_s)
        return p.gripper_open_rad + s * (p.gripper_closed_rad - p.gripper_open_rad)
