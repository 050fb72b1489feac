"""Post-grasp stitch execution: closed-loop inverse kinematics (CLIK, the paper's ref. [26]) at
1 kHz with the paper's joint saturation policy.

    qdot = J^-1(q) (xdot_d + K e),   e = [p_d - p; log(R_d R^T)],   q <- clip(q + qdot dt, q-, q+)

J is the PSM geometric Jacobian at the tool tip (Pinocchio). Near a singularity the inverse is
damped (damped least squares with a damping that grows only when the smallest singular value falls
below ``singular_threshold``), so the large joint speeds that a singularity causes show, but the
integration stays finite. A joint clipped at its limit is "saturated": the tip then leaves the
planned path, which is what experiment 1 shows.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from app.errors import NeedleGuideError
from app.grasp.cost import JointLimits
from app.kinematics.se3 import Array, orientation_error
from app.models.pinocchio_models import TOOL_TIP_FRAME

__all__ = ["ClikOptions", "StitchExecution", "clik_joint_velocity", "min_jerk", "min_jerk_at", "run_clik"]


def min_jerk(t: Array, duration_s: float) -> tuple[Array, Array]:
    """Minimum-jerk time law s(t) in [0, 1] and ds/dt."""
    tau = np.clip(t / duration_s, 0.0, 1.0)
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    ds = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / duration_s
    return s, ds


def min_jerk_at(t_s: float, duration_s: float) -> tuple[float, float]:
    """:func:`min_jerk` at one time, in floats: for per-period callers (the simulated hand every 1 ms), where
    one-element arrays cost ~10 us a call. Agrees with :func:`min_jerk` to rounding."""
    tau = min(max(t_s / duration_s, 0.0), 1.0)
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    ds = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / duration_s
    return s, ds


@dataclass(frozen=True)
class ClikOptions:
    dt_s: float = 1e-3  # 1 kHz, the paper's lower-level loop
    gain_per_s: float = 200.0  # CLIK error gain K [1/s], well inside the 1/dt = 1000 stability bound
    singular_threshold: float = 1e-3  # smallest singular value below which the inverse is damped
    max_damping: float = 1e-2

    def every(self, periods: int) -> ClikOptions:
        """The same loop run once every ``periods`` periods: dt that many times longer and the gain K' with
        (1 - K' n dt) = (1 - K dt)^n, so a held target's error shrinks per n periods as n steps of this loop
        shrink it (exactly where J is constant over the n periods; the ratio is 0.8^n at the defaults)."""
        if periods < 1:
            raise NeedleGuideError(f"periods must be at least 1, got {periods!r}")
        if periods == 1:
            return self  # (1 - 0.8) / dt is not 200 to the last bit
        contraction = (1.0 - self.gain_per_s * self.dt_s) ** periods
        dt_s = self.dt_s * periods
        return ClikOptions(dt_s, (1.0 - contraction) / dt_s, self.singular_threshold, self.max_damping)


@dataclass
class StitchExecution:
    """Time series of one executed stitch and its outcome."""

    t_s: Array  # (T,)
    q: Array  # (T, 6)
    qdot: Array  # (T, 6) joint speeds after saturation [rad/s, m/s]
    p_desired: Array  # (T, 3) base frame
    p_actual: Array  # (T, 3)
    error_m: Array  # (T,) position tracking error
    error_rad: Array  # (T,) orientation tracking error
    saturated: Array  # (T, 6) bool
    limits: JointLimits
    slots: list[dict[str, float | int]] = field(default_factory=list)

    @property
    def joint_limit_hit(self) -> bool:
        return bool(np.any(self.saturated))

    @property
    def saturated_joints(self) -> list[int]:
        return [int(j) + 1 for j in np.flatnonzero(np.any(self.saturated, axis=0))]

    @property
    def max_joint_speed(self) -> list[float]:
        return [float(v) for v in np.max(np.abs(self.qdot), axis=0)]

    @property
    def peak_revolute_speed(self) -> tuple[float, int]:
        speeds = np.where(self.limits.revolute, np.max(np.abs(self.qdot), axis=0), -1.0)
        j = int(np.argmax(speeds))
        return float(speeds[j]), j + 1

    @property
    def min_limit_margin(self) -> float:
        """Smallest distance to a limit along the stitch, as a fraction of that joint's range."""
        lo, hi = self.limits.lower, self.limits.upper
        margin = np.minimum(self.q - lo, hi - self.q) / (hi - lo)
        return float(np.min(margin))

    def summary(self) -> dict[str, object]:
        peak, joint = self.peak_revolute_speed
        return {
            "joint_limit_hit": self.joint_limit_hit,
            "saturated_joints": self.saturated_joints,
            "saturation_slots": self.slots,
            "max_tracking_error_m": float(np.max(self.error_m)),
            "max_orientation_error_rad": float(np.max(self.error_rad)),
            "max_joint_speed": self.max_joint_speed,
            "peak_joint_speed_rad_s": peak,
            "peak_joint_speed_joint": joint,
            "min_limit_margin": self.min_limit_margin,
        }


def _slots(t: Array, saturated: Array) -> list[dict[str, float | int]]:
    """Contiguous time slots during which each joint was saturated."""
    out: list[dict[str, float | int]] = []
    for j in range(saturated.shape[1]):
        col = saturated[:, j].astype(np.int8)
        edges = np.diff(np.concatenate(([0], col, [0])))
        for start, stop in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True):
            out.append({"joint": j + 1, "t_start_s": float(t[start]), "t_end_s": float(t[stop - 1])})
    return out


def clik_joint_velocity(J: Array, rhs: Array, options: ClikOptions) -> Array:
    """qdot = J^-1 rhs, damped least squares only when the smallest singular value is below threshold."""
    sigma_min = np.linalg.svd(J, compute_uv=False)[-1]
    if sigma_min > options.singular_threshold:
        return np.asarray(np.linalg.solve(J, rhs), dtype=float)
    damping = options.max_damping * (1.0 - (sigma_min / options.singular_threshold) ** 2)
    return np.asarray(J.T @ np.linalg.solve(J @ J.T + damping**2 * np.eye(6), rhs), dtype=float)


def run_clik(
    model: pin.Model,
    limits: JointLimits,
    desired: Callable[[Array], tuple[Array, Array]],
    q0: Array,
    duration_s: float,
    options: ClikOptions | None = None,
) -> StitchExecution:
    """Track ``desired(t) -> (T_base_tip (T,4,4), twist (T,6))`` from ``q0`` for ``duration_s``."""
    opt = options or ClikOptions()
    data = model.createData()
    frame = model.getFrameId(TOOL_TIP_FRAME)
    steps = round(duration_s / opt.dt_s) + 1
    t = np.arange(steps) * opt.dt_s
    T_d, twist_d = desired(t)
    q = np.clip(np.asarray(q0, dtype=float), limits.lower, limits.upper)
    qs = np.empty((steps, 6))
    qdots = np.zeros((steps, 6))
    p_act = np.empty((steps, 3))
    err_m = np.empty(steps)
    err_rad = np.empty(steps)
    sat = np.zeros((steps, 6), dtype=bool)
    for k in range(steps):
        pin.framesForwardKinematics(model, data, q)
        oMf = data.oMf[frame]
        e_p = T_d[k, :3, 3] - oMf.translation
        e_r = orientation_error(T_d[k, :3, :3], oMf.rotation)
        qs[k], p_act[k] = q, oMf.translation
        err_m[k], err_rad[k] = np.linalg.norm(e_p), np.linalg.norm(e_r)
        if k == steps - 1:
            break
        J = pin.computeFrameJacobian(model, data, q, frame, pin.LOCAL_WORLD_ALIGNED)
        rhs = twist_d[k] + opt.gain_per_s * np.concatenate((e_p, e_r))
        qdot = clik_joint_velocity(J, rhs, opt)
        q_next = q + qdot * opt.dt_s
        clipped = np.clip(q_next, limits.lower, limits.upper)
        sat[k + 1] = clipped != q_next
        qdots[k + 1] = (clipped - q) / opt.dt_s
        q = clipped
    return StitchExecution(t, qs, qdots, T_d[:, :3, 3], p_act, err_m, err_rad, sat, limits, _slots(t, sat))
