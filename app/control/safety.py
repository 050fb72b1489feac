"""Always-on safety for the wrench sent to the master: caps, rate limits, NaN/stale rejection, gain checks.

Default caps, and why. The MTM's translational axes are driven by the shoulder and elbow motors and
render a few newtons continuously; 3 N is felt clearly as a pull yet is easily overridden by a hand
(the dVRK itself caps only motor current, so force limits are the application's job). The wrist
joints (4–7) are small capstan-driven motors whose continuous torques are a few tenths of N·m at the
joint; 0.1 N·m about a gimbal held between the fingers is a distinct cue that cannot wrest it away.
Table I's rotational stiffness (100 N·m/rad) reaches that cap at 1 mrad, so the default rotational
working error is 1 mrad: Table I gains pass validation, and beyond 1 mrad the rotational cue is a
constant 0.1 N·m toward the target. Gains meant for hardware should lower K_p,rot (≈1 N·m/rad).

Rates: 100 N/s and 3 N·m/s bring a full-cap cue on in about 30 ms, fast enough to feel immediate,
slow enough to avoid a knock when a target jumps. Inputs older than 50 ms (five dVRK ROS periods at
100 Hz) are stale.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from app.control.errors import InvalidGain, InvalidLimit
from app.control.gains import ImpedanceGains
from app.errors import require_positive_fields
from app.kinematics.se3 import Array

__all__ = [
    "DEFAULT_CONTROL_PERIOD_S",
    "SafeWrench",
    "SafetyLimits",
    "WrenchSafetyFilter",
    "WrenchStatus",
    "discrete_loop_spectral_radius",
    "validate_gains",
]

DEFAULT_CONTROL_PERIOD_S = 1e-3  # dVRK teleoperation loop, 1 kHz


@dataclass(frozen=True)
class SafetyLimits:
    """Caps [N, N·m], rate limits [N/s, N·m/s], input age [s] and working error [m, rad]."""

    force_cap_N: float = 3.0
    torque_cap_Nm: float = 0.1
    force_rate_N_per_s: float = 100.0
    torque_rate_Nm_per_s: float = 3.0
    max_input_age_s: float = 0.05
    max_error_m: float = 0.03
    max_error_rad: float = 0.001

    def __post_init__(self) -> None:
        require_positive_fields(self, InvalidLimit)


class WrenchStatus(StrEnum):
    OK = "ok"
    CAPPED = "capped"
    RATE_LIMITED = "rate_limited"
    NAN_INPUT = "nan_input"
    STALE_INPUT = "stale_input"


@dataclass(frozen=True)
class SafeWrench:
    wrench_world: Array  # [N, N·m], tip wrench in base axes, never above the caps
    status: WrenchStatus


def _limit_norm(vector: Array, bound: float) -> tuple[Array, bool]:
    norm = math.sqrt(vector.dot(vector))  # np.linalg.norm's own sum for a real vector, without its overhead
    if norm <= bound:
        return vector, False
    return vector * (bound / norm), True


class WrenchSafetyFilter:
    """Cap, then rate-limit, a guidance wrench; zero it exactly for NaN or stale input.

    Force and torque are limited by their Euclidean norms, so the direction is kept. Capping first
    and rate-limiting towards the capped value keeps every output inside the caps (the caps are
    convex). A rejected input resets the output to exactly zero; the cue then ramps back up.
    """

    def __init__(self, limits: SafetyLimits | None = None) -> None:
        self.limits = limits if limits is not None else SafetyLimits()
        self.reset()

    def reset(self) -> None:
        self._last = np.zeros(6)
        self._last_now_s: float | None = None

    def _reject(self, status: WrenchStatus, now_s: float) -> SafeWrench:
        self._last = np.zeros(6)
        self._last_now_s = now_s if math.isfinite(now_s) else None
        return SafeWrench(np.zeros(6), status)

    def apply(self, wrench_world: Array, *, input_stamp_s: float, now_s: float) -> SafeWrench:
        """``input_stamp_s``: time of the oldest input the wrench was computed from."""
        w = np.asarray(wrench_world, dtype=float)
        if w.shape != (6,) or not np.isfinite(w).all() or not math.isfinite(input_stamp_s) or not math.isfinite(now_s):
            return self._reject(WrenchStatus.NAN_INPUT, now_s)
        age = now_s - input_stamp_s
        if age > self.limits.max_input_age_s or age < 0.0:
            return self._reject(WrenchStatus.STALE_INPUT, now_s)
        lim = self.limits
        force, force_capped = _limit_norm(w[:3], lim.force_cap_N)
        torque, torque_capped = _limit_norm(w[3:], lim.torque_cap_Nm)
        dt = DEFAULT_CONTROL_PERIOD_S if self._last_now_s is None else max(now_s - self._last_now_s, 0.0)
        d_force, force_rated = _limit_norm(force - self._last[:3], lim.force_rate_N_per_s * dt)
        d_torque, torque_rated = _limit_norm(torque - self._last[3:], lim.torque_rate_Nm_per_s * dt)
        out = self._last + np.concatenate((d_force, d_torque))
        self._last, self._last_now_s = out, now_s
        if force_rated or torque_rated:
            status = WrenchStatus.RATE_LIMITED
        elif force_capped or torque_capped:
            status = WrenchStatus.CAPPED
        else:
            status = WrenchStatus.OK
        return SafeWrench(out.copy(), status)


def discrete_loop_spectral_radius(
    *, mass: float, stiffness: float, damping: float, dt_s: float, delay_samples: int = 1
) -> float:
    """Spectral radius of one axis of eq. (22) sampled at dt_s: exact zero-order-hold discretisation of
    m x'' = u with u_k = -K_p x_{k-d} - K_d x'_{k-d} (d samples of measurement-to-command delay)."""
    d = max(int(delay_samples), 0)
    n = 2 * (d + 1)
    A = np.zeros((n, n))
    A[0, 0], A[0, 1], A[1, 1] = 1.0, dt_s, 1.0
    b = np.array([dt_s**2 / (2.0 * mass), dt_s / mass])
    A[:2, 2 * d] += -stiffness * b
    A[:2, 2 * d + 1] += -damping * b
    for k in range(d):  # shift register of past states
        A[2 * (k + 1) : 2 * (k + 2), 2 * k : 2 * (k + 1)] = np.eye(2)
    return float(np.max(np.abs(np.linalg.eigvals(A))))


def validate_gains(
    gains: ImpedanceGains,
    limits: SafetyLimits | None = None,
    *,
    dt_s: float = DEFAULT_CONTROL_PERIOD_S,
    apparent_mass: Array | None = None,
) -> ImpedanceGains:
    """Refuse gains whose sampled loop is unstable or whose spring exceeds the cap at the working error.

    ``apparent_mass`` is the mass the loop really acts on: M_m in joint-effort mode (the default); the
    arm's own Cartesian inertia in wrench mode (``body/servo_cf``), where M_m is not rendered.
    Positivity, finiteness and bounds are already enforced by :class:`ImpedanceGains`.
    """
    limits = limits if limits is not None else SafetyLimits()
    masses = gains.mass if apparent_mass is None else np.asarray(apparent_mass, dtype=float)
    axes = ("x", "y", "z", "rx", "ry", "rz")
    for i, axis in enumerate(axes):
        rho = discrete_loop_spectral_radius(
            mass=float(masses[i]), stiffness=float(gains.stiffness[i]), damping=float(gains.damping[i]), dt_s=dt_s
        )
        if rho >= 1.0:
            raise InvalidGain(
                f"axis {axis}: K_p={gains.stiffness[i]:g}, K_d={gains.damping[i]:g} on mass {masses[i]:g} is unstable "
                f"at {1.0 / dt_s:g} Hz (spectral radius {rho:.4f}); lower K_d/mass (need K_d dt/m well below 1)"
            )
        translational = i < 3
        cap = limits.force_cap_N if translational else limits.torque_cap_Nm
        err = limits.max_error_m if translational else limits.max_error_rad
        if gains.stiffness[i] * err > cap * (1.0 + 1e-12):
            unit = ("N", "m") if translational else ("N·m", "rad")
            raise InvalidGain(
                f"axis {axis}: K_p={gains.stiffness[i]:g} gives {gains.stiffness[i] * err:g} {unit[0]} at the working "
                f"error {err:g} {unit[1]}, above the cap {cap:g} {unit[0]}; allowed K_p <= {cap / err:g}"
            )
    return gains
