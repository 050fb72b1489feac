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

import numba as nb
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


_jit = nb.njit(cache=True, fastmath=False, nogil=True)


def all_finite(values: Array) -> bool:
    """Every entry finite (no NaN, no infinity), for an array of any shape. Not compiled: numba compiles
    one variant per layout and writability, and decoded messages come read-only, so a variant first met in
    the 1 kHz loop would compile there."""
    return bool(np.isfinite(values).all())


@_jit
def _limited(x0: float, x1: float, x2: float, bound: float) -> tuple[float, float, float, bool]:
    norm = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    if norm <= bound:
        return x0, x1, x2, False
    k = bound / norm
    return x0 * k, x1 * k, x2 * k, True


@_jit
def _cap_and_rate(
    w: Array, last: Array, force_cap: float, torque_cap: float, force_step: float, torque_step: float
) -> tuple[Array, bool, bool]:
    """The wrench capped by norm, then moved from ``last`` by at most the steps: (out, capped, rate-limited)."""
    f0, f1, f2, f_capped = _limited(w[0], w[1], w[2], force_cap)
    t0, t1, t2, t_capped = _limited(w[3], w[4], w[5], torque_cap)
    d0, d1, d2, f_rated = _limited(f0 - last[0], f1 - last[1], f2 - last[2], force_step)
    e0, e1, e2, t_rated = _limited(t0 - last[3], t1 - last[4], t2 - last[5], torque_step)
    out = np.empty(6)
    out[0], out[1], out[2] = last[0] + d0, last[1] + d1, last[2] + d2
    out[3], out[4], out[5] = last[3] + e0, last[4] + e1, last[5] + e2
    return out, f_capped or t_capped, f_rated or t_rated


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
        if w.shape != (6,) or not all_finite(w) or not math.isfinite(input_stamp_s) or not math.isfinite(now_s):
            return self._reject(WrenchStatus.NAN_INPUT, now_s)
        age = now_s - input_stamp_s
        if age > self.limits.max_input_age_s or age < 0.0:
            return self._reject(WrenchStatus.STALE_INPUT, now_s)
        lim = self.limits
        dt = DEFAULT_CONTROL_PERIOD_S if self._last_now_s is None else max(now_s - self._last_now_s, 0.0)
        steps = lim.force_rate_N_per_s * dt, lim.torque_rate_Nm_per_s * dt
        out, capped, rated = _cap_and_rate(w, self._last, lim.force_cap_N, lim.torque_cap_Nm, *steps)
        self._last, self._last_now_s = out, now_s
        if rated:
            status = WrenchStatus.RATE_LIMITED
        elif capped:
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
