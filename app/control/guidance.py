"""The guidance controller: eq. (18) target in, eqs. (20)–(21) law, always-on safety, optional tank.

One :meth:`GuidanceController.update` per control period. The spring–damper wrench K_p x~ + K_d x~'
is computed, then capped, rate-limited and zeroed on NaN/stale input by
:class:`app.control.safety.WrenchSafetyFilter`, then (if a tank is given) made passive by
:class:`app.control.passivity.EnergyTank`. The result is sent either as joint efforts (eq. 20 with the
safe wrench in place of the raw one, ``servo_jf``) or as the wrench alone (``body/servo_cf``).

Bad input. A non-finite or stale target gives exactly zero guidance wrench; in effort mode the
efforts then only render M_m and compensate the arm (a free, gravity-compensated master). A
non-finite or stale joint state gives a zero wrench and no efforts at all (``efforts_mtm_Nm`` None):
nothing safe can be computed, so nothing is sent and the arm's watchdog holds it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from app.control.impedance import CartesianImpedance
from app.control.passivity import EnergyTank
from app.control.safety import DEFAULT_CONTROL_PERIOD_S, SafetyLimits, WrenchSafetyFilter, WrenchStatus, all_finite
from app.kinematics.mtm import wrench_body_from_world
from app.kinematics.se3 import Array

__all__ = ["GuidanceCommand", "GuidanceController", "GuidanceMode"]


class GuidanceMode(StrEnum):
    JOINT_EFFORTS = "servo_jf"
    CARTESIAN_WRENCH = "body/servo_cf"


@dataclass(frozen=True)
class GuidanceCommand:
    mode: GuidanceMode
    wrench_tip_world: Array  # safe guidance wrench [N, N·m], base axes
    wrench_tip_body: Array  # the same in tip axes (``body/servo_cf``); zero when the state is invalid
    efforts_mtm_Nm: Array | None  # ``servo_jf`` efforts; None in wrench mode or when nothing may be sent
    status: WrenchStatus
    tank_energy_J: float | None
    T_base_tip: Array | None = None  # the tip pose the law evaluated (None when the state was invalid)


def _finite(*arrays: Array) -> bool:
    return all(all_finite(np.asarray(a, dtype=float)) for a in arrays)


class GuidanceController:
    """Law + safety + optional energy tank, in one of the two output modes."""

    def __init__(
        self,
        law: CartesianImpedance,
        *,
        mode: GuidanceMode = GuidanceMode.JOINT_EFFORTS,
        limits: SafetyLimits | None = None,
        tank: EnergyTank | None = None,
        dt_s: float = DEFAULT_CONTROL_PERIOD_S,
    ) -> None:
        self.law = law
        self.mode = mode
        self.safety = WrenchSafetyFilter(limits)
        self.tank = tank
        self.dt_s = dt_s

    def warm_up(self, q_mtm: Array) -> None:
        """Run the compiled parts of the law and the filter once at ``q_mtm`` (numba compiles them, or loads
        them from its disk cache, at the first call: seconds on a slow machine, which a 1 kHz loop must not
        spend in its first period). Leaves the filter and the tank as they were."""
        q = np.asarray(q_mtm, dtype=float)
        T = self.law.kinematics.tip_pose(q)
        raw = self.law.guidance_wrench(q, np.zeros_like(q), T)
        WrenchSafetyFilter(self.safety.limits).apply(raw.wrench_guidance_world, input_stamp_s=0.0, now_s=0.0)
        self.law.joint_efforts(q, np.zeros_like(q), T, wrench_guidance_world=np.zeros(6), wrench_hand_world=np.zeros(6))

    def _tank_within_caps(self, wrench_world: Array, twist_world: Array) -> Array:
        """The tank's wrench, its force and torque norms limited to the caps again: the tank's local damper
        is added after the safety filter and alone could push a capped cue over the cap (seen: 4.7 N against
        3 N). When it was limited, the tank keeps the smaller of its own account and an exact one of the
        wrench actually sent (E - w . twist dt), so it never credits more than was absorbed; both are >= 0."""
        assert self.tank is not None
        before_J = self.tank.energy_J
        out = self.tank.apply(wrench_world, twist_world, self.dt_s)
        limits = self.safety.limits
        force, torque = out[:3], out[3:]
        f, t = float(np.linalg.norm(force)), float(np.linalg.norm(torque))
        if f <= limits.force_cap_N and t <= limits.torque_cap_Nm:
            return out
        capped = np.concatenate(
            (force * (limits.force_cap_N / f if f > limits.force_cap_N else 1.0),
             torque * (limits.torque_cap_Nm / t if t > limits.torque_cap_Nm else 1.0))
        )  # fmt: skip
        exact_J = before_J - float(capped @ np.asarray(twist_world, dtype=float)) * self.dt_s
        self.tank.energy_J = max(0.0, min(self.tank.energy_J, exact_J))
        return capped

    def update(
        self,
        *,
        q_mtm: Array,
        qd_mtm: Array,
        state_stamp_s: float,
        T_base_target: Array,
        target_stamp_s: float,
        now_s: float,
        wrench_hand_world: Array | None = None,
        wrench_hand_body: Array | None = None,
    ) -> GuidanceCommand:
        """One period. The hand's wrench, if known, in base axes or in tip axes (``wrench_hand_body``, as
        ``body/measured_cf`` reports it; turned to base axes with the tip pose the law evaluates anyway)."""
        limits = self.safety.limits
        state_ok = (
            _finite(q_mtm, qd_mtm)
            and math.isfinite(state_stamp_s)
            and 0.0 <= now_s - state_stamp_s <= limits.max_input_age_s
        )
        tank_energy = None if self.tank is None else self.tank.energy_J
        if not state_ok:
            safe = self.safety.apply(np.full(6, np.nan), input_stamp_s=state_stamp_s, now_s=now_s)
            status = WrenchStatus.NAN_INPUT if not _finite(q_mtm, qd_mtm) else WrenchStatus.STALE_INPUT
            return GuidanceCommand(self.mode, safe.wrench_world, np.zeros(6), None, status, tank_energy)
        target_ok = _finite(T_base_target)
        T_target = np.asarray(T_base_target, dtype=float) if target_ok else np.eye(4)
        raw = self.law.guidance_wrench(q_mtm, qd_mtm, T_target)
        stamp = min(state_stamp_s, target_stamp_s) if target_ok else math.nan
        safe = self.safety.apply(raw.wrench_guidance_world, input_stamp_s=stamp, now_s=now_s)
        wrench = safe.wrench_world
        if self.tank is not None:
            wrench = self._tank_within_caps(wrench, raw.tip.twist_tip)
            tank_energy = self.tank.energy_J
        body = wrench_body_from_world(raw.tip.T_base_tip, wrench)
        efforts = None
        if self.mode is GuidanceMode.JOINT_EFFORTS:
            if wrench_hand_world is None and wrench_hand_body is not None:
                R = raw.tip.T_base_tip[:3, :3]
                wrench_hand_world = np.concatenate((R @ wrench_hand_body[:3], R @ wrench_hand_body[3:]))
            w_h = None if wrench_hand_world is None or not _finite(wrench_hand_world) else wrench_hand_world
            efforts = self.law.joint_efforts(
                q_mtm, qd_mtm, T_target, wrench_guidance_world=wrench, wrench_hand_world=w_h, evaluated=raw
            ).efforts_mtm_Nm
        return GuidanceCommand(self.mode, wrench, body, efforts, safe.status, tank_energy, raw.tip.T_base_tip)
