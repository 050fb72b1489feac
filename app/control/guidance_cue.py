"""One period's cue for the guidance loop, bus-free: eq. (18) latched, the target mapped, the law run.

:class:`GuidanceCue` holds the law and its controller (:class:`app.control.GuidanceController`), the
coupling of eq. (18) (p_c = p_mtm - R_c p_psm / scale, R_align = I, so the hand's position then maps to
the PSM's position then, as the teleoperation's latch does) and the registration R_c, configured or learned
at the first coupling and kept for the object's life. It computes either the cue or, when there is none to
give, the zero cue: in effort mode the efforts still render the master free (gravity and friction
compensated), in wrench mode a zero wrench.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from app.control.gains import ImpedanceGains
from app.control.guidance import GuidanceController, GuidanceMode
from app.control.impedance import CartesianImpedance
from app.control.master_slave import MasterSlaveMapping
from app.control.passivity import EnergyTank
from app.control.safety import SafetyLimits
from app.control.teleoperation import DEFAULT_ALIGNMENT_TOLERANCE_RAD, rotation_angle
from app.kinematics.se3 import Array

__all__ = [
    "CueOutput",
    "CueSetting",
    "GuidanceCue",
    "SetGains",
    "SetLimits",
    "SetScale",
    "SetTank",
    "Target",
    "cartesian_mass",
]


@dataclass(frozen=True, slots=True)
class SetGains:
    gains: ImpedanceGains  # checked (validate_gains) before it is queued


@dataclass(frozen=True, slots=True)
class SetTank:
    on: bool  # the passivity tank (a fresh, full one when switched on)


@dataclass(frozen=True, slots=True)
class SetLimits:
    limits: SafetyLimits


@dataclass(frozen=True, slots=True)
class SetScale:
    scale: float  # the teleoperation scale; eq. (18) is latched again with it


CueSetting = SetGains | SetTank | SetLimits | SetScale


@dataclass(frozen=True)
class Target:
    """The guidance target from the newest optimum: the PSM tool pose of z*, or why there is none."""

    T_psmbase_tip: Array | None
    reason: str | None
    z_star: tuple[float, float] | None = None
    arrival_s: float = math.inf  # when its optimum arrived (monotonic [s]); +inf: never stale (tests, no optimum)


@dataclass
class CueOutput:
    """What one period commands."""

    wrench_world: Array  # [N, N·m] the cue at the tip, base axes
    status: str
    efforts: Array | None = None  # servo_jf
    wrench_body: Array | None = None  # body/servo_cf
    energy_J: float | None = None
    distance_m: float | None = None
    orientation_error_rad: float | None = None


def cartesian_mass(law: CartesianImpedance, q_mtm: Array) -> Array:
    """Diagonal of the arm's own Cartesian inertia (J M^-1 J^T)^-1 at q: what ``body/servo_cf`` acts on."""
    import pinocchio as pin

    M = pin.crba(law.model, law.data, q_mtm)
    M = np.triu(M) + np.triu(M, 1).T
    J = law.kinematics.jacobian(q_mtm)
    inv = J @ np.linalg.solve(M, J.T)
    return np.asarray(np.diag(np.linalg.inv(inv + 1e-9 * np.eye(6))), dtype=float)


class GuidanceCue:
    """Law, controller and coupling of the guidance (module docstring)."""

    def __init__(
        self,
        law: CartesianImpedance,
        *,
        mode: GuidanceMode,
        limits: SafetyLimits,
        dt_s: float,
        scale: float,
        registration: Array | None = None,
    ) -> None:
        self.law = law
        self.mode = mode
        self.controller = GuidanceController(law, mode=mode, limits=limits, dt_s=dt_s)
        self.scale = scale
        self.registration = registration  # R_c of eq. 18, None until learned
        self.mapping: MasterSlaveMapping | None = None
        self.couplings = 0  # times eq. (18) was latched
        self._goal: tuple[Array, MasterSlaveMapping, Array] | None = None  # (target, mapping, T_goal) last mapped

    @property
    def limits(self) -> SafetyLimits:
        return self.controller.safety.limits

    @property
    def tank_on(self) -> bool:
        return self.controller.tank is not None

    def apply(self, setting: CueSetting) -> None:
        """Put a setting in force (from the loop's thread, between periods)."""
        if isinstance(setting, SetGains):
            self.law.gains = setting.gains
        elif isinstance(setting, SetTank):
            self.controller.tank = EnergyTank() if setting.on else None
        elif isinstance(setting, SetLimits):
            self.controller.safety.limits = setting.limits
        else:
            self.scale, self.mapping = float(setting.scale), None

    def couple(self, q_mtm: Array, T_psmbase_tip: Array) -> float | None:
        """Latch eq. (18) where the arms are now, through the registration: the configured one, else the one
        learned at the first coupling (at start the PSM holds the orientation the MTM commands). Re-learning
        R_c at every re-latch would bake whatever orientation the PSM failed to follow then (a wrist at its
        limit, a lagging tool) into the rotation that also maps every position: the hand would then be pulled
        to a pose that does not command z*. Returns how far [rad] the PSM then is from the orientation the MTM
        commands when beyond the teleoperation's alignment tolerance, else None."""
        T_mtm = self.law.kinematics.tip_pose(q_mtm)
        learned = self.registration is None
        self.mapping = MasterSlaveMapping.latched(T_mtm, T_psmbase_tip, self.scale, self.registration)
        self.registration = self.mapping.R_mtmbase_psmbase
        self.couplings += 1
        if learned:
            return None
        off = rotation_angle(self.mapping.mtm_from_psm(T_psmbase_tip)[:3, :3].T @ T_mtm[:3, :3])
        return off if off > DEFAULT_ALIGNMENT_TOLERANCE_RAD else None

    def _goal_pose(self, T_psmbase_target: Array, mapping: MasterSlaveMapping) -> Array:
        """Eq. (18) applied to the target, computed again only when the target or the coupling changed (a
        new optimum comes about once a second, a coupling at an enable): the same pose every period."""
        last = self._goal
        if last is not None and last[0] is T_psmbase_target and last[1] is mapping:
            return last[2]
        T_goal = mapping.mtm_from_psm(T_psmbase_target)
        self._goal = (T_psmbase_target, mapping, T_goal)
        return T_goal

    def zero(self, q_mtm: Array, qd_mtm: Array, wrench_hand_world: Array | None = None) -> CueOutput:
        """The zero cue; the next cue ramps in from zero at the rate limits."""
        self.controller.safety.reset()
        if self.mode is GuidanceMode.CARTESIAN_WRENCH:
            return CueOutput(np.zeros(6), "ok", wrench_body=np.zeros(6))
        T_tip = self.law.kinematics.tip_pose(q_mtm)
        step = self.law.joint_efforts(
            q_mtm, qd_mtm, T_tip, wrench_guidance_world=np.zeros(6), wrench_hand_world=wrench_hand_world
        )
        return CueOutput(np.zeros(6), "ok", efforts=step.efforts_mtm_Nm)

    def cue(
        self,
        T_psmbase_target: Array | None,
        q_mtm: Array,
        qd_mtm: Array,
        *,
        state_arrival_s: float,
        now_s: float,
        wrench_hand_body: Array | None = None,
    ) -> CueOutput:
        """The cue toward the target through the latched coupling; the zero cue (with the hand's wrench
        compensated in effort mode) without a target or a coupling."""
        if T_psmbase_target is None or self.mapping is None:
            w_h = None
            if wrench_hand_body is not None:
                R = self.law.kinematics.tip_pose(q_mtm)[:3, :3]
                w_h = np.concatenate((R @ wrench_hand_body[:3], R @ wrench_hand_body[3:]))
            return self.zero(q_mtm, qd_mtm, w_h)
        T_goal = self._goal_pose(T_psmbase_target, self.mapping)
        cmd = self.controller.update(
            q_mtm=q_mtm, qd_mtm=qd_mtm, state_stamp_s=state_arrival_s, T_base_target=T_goal,
            target_stamp_s=now_s, now_s=now_s, wrench_hand_body=wrench_hand_body,
        )  # fmt: skip
        T_tip = self.law.kinematics.tip_pose(q_mtm) if cmd.T_base_tip is None else cmd.T_base_tip
        return CueOutput(
            cmd.wrench_tip_world,
            cmd.status.value,
            efforts=cmd.efforts_mtm_Nm,
            wrench_body=cmd.wrench_tip_body,
            energy_J=cmd.tank_energy_J,
            distance_m=float(np.linalg.norm(T_tip[:3, 3] - T_goal[:3, 3])),
            orientation_error_rad=rotation_angle(T_tip[:3, :3] @ T_goal[:3, :3].T),
        )
