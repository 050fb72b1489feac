"""Closed-loop step response of the guidance (plant + eqs. 20–21 at 1 kHz) against eq. (22).

The MTM is put at a pose offset from the target along one task axis, at rest, and released with no
operator force. Along that axis eq. (22) predicts the free response of a second-order system,

    e(t) = e0 exp(-zeta wn t) (cos wd t + zeta / sqrt(1 - zeta²) sin wd t),   wd = wn sqrt(1 - zeta²)

(critically and over-damped axes use their own closed forms). The measured natural frequency and
damping ratio are identified by least squares on e'' = -wn² e - 2 zeta wn e' + c over the run (c
absorbs a static offset, e.g. from a gravity-model error). Settling is the last time |e| exceeds
2 % of the step; overshoot is the largest excursion past the target, as fractions of the step.

Released from the default 0.01 m (translation) or 0.1 rad (rotation) the spring–damper wrench at
Table I gains is 1 N or 10 N·m, far above the rotational safety cap: by default the law runs
uncapped, as an analysis of eq. (22); pass ``limits`` to see the capped response.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pinocchio as pin

from app.control.errors import InvalidGuidanceInput
from app.control.gains import ImpedanceGains
from app.control.impedance import CartesianImpedance
from app.control.safety import SafetyLimits, WrenchSafetyFilter
from app.kinematics.mtm import MtmKinematics
from app.kinematics.se3 import Array
from app.models import build_mtm_model, load_mtm
from app.sim.mtm_plant import PLANT_PERIOD_S, MtmPlant

__all__ = [
    "AXES",
    "DEFAULT_OFFSET_M",
    "DEFAULT_OFFSET_RAD",
    "NOMINAL_Q_MTM_DEG",
    "SETTLING_BAND",
    "analytic_free_response",
    "run_step_response",
    "second_order_metrics",
]

AXES = ("x", "y", "z", "rx", "ry", "rz")
DEFAULT_OFFSET_M = 0.01  # a 1 cm release, as in the paper's step response (Sec. VI-A)
DEFAULT_OFFSET_RAD = 0.1  # about 5.7 degrees
SETTLING_BAND = 0.02  # 2 % settling
# Well inside the MTMR limits (sawIntuitiveResearchKit share/kinematic/MTMR.json) and away from
# singularities: smallest singular value of the tip Jacobian 0.19, wrist axes well apart.
NOMINAL_Q_MTM_DEG = (-10.0, 20.0, 10.0, 60.0, 60.0, 10.0, 0.0)


def analytic_free_response(t_s: Array, *, natural_frequency: float, damping_ratio: float) -> Array:
    """Free response of x'' + 2 zeta wn x' + wn² x = 0 from x = 1, x' = 0 (eq. 22, w_h = 0)."""
    wn, z = natural_frequency, damping_ratio
    t = np.asarray(t_s, dtype=float)
    if z < 1.0 - 1e-9:
        wd = wn * math.sqrt(1.0 - z * z)
        return np.exp(-z * wn * t) * (np.cos(wd * t) + z / math.sqrt(1.0 - z * z) * np.sin(wd * t))
    if z <= 1.0 + 1e-9:
        return np.exp(-wn * t) * (1.0 + wn * t)
    s = wn * math.sqrt(z * z - 1.0)
    r1, r2 = -z * wn + s, -z * wn - s
    return (r2 * np.exp(r1 * t) - r1 * np.exp(r2 * t)) / (r2 - r1)


def second_order_metrics(t_s: Array, response_fraction: Array) -> tuple[float, float | None]:
    """(overshoot, 2 % settling time) of a normalised free response that starts at 1 and decays to 0."""
    overshoot = max(0.0, float(-np.min(response_fraction)))
    outside = np.flatnonzero(np.abs(response_fraction) > SETTLING_BAND)
    if outside.size == 0:
        return overshoot, 0.0
    last = int(outside[-1])
    if last >= len(t_s) - 1:
        return overshoot, None  # not settled within the run
    # Interpolate the crossing of the band between the last sample outside and the next one.
    a, b = abs(response_fraction[last]), abs(response_fraction[last + 1])
    frac = (a - SETTLING_BAND) / (a - b) if a != b else 0.0
    return overshoot, float(t_s[last] + frac * (t_s[last + 1] - t_s[last]))


def _identify(e: Array, e_dot: Array, dt: float) -> tuple[float, float]:
    """wn, zeta from least squares on e'' = a e + b e' + c (e'' by central differences of e')."""
    e_ddot = (e_dot[2:] - e_dot[:-2]) / (2.0 * dt)
    A = np.column_stack((e[1:-1], e_dot[1:-1], np.ones(len(e_ddot))))
    (a, b, _), *_ = np.linalg.lstsq(A, e_ddot, rcond=None)
    if a >= 0.0:
        return float("nan"), float("nan")
    wn = math.sqrt(-a)
    return wn, float(-b / (2.0 * wn))


def _displaced_start(kin: MtmKinematics, q_nominal: Array, T_target: Array, e0: Array) -> Array:
    """Joint angles whose pose error to T_target is exactly e0 (Newton on the analytical Jacobian)."""
    T_start = T_target.copy()
    T_start[:3, 3] += e0[:3]
    T_start[:3, :3] = pin.exp3(e0[3:]) @ T_target[:3, :3]
    q = q_nominal.copy()
    for _ in range(50):
        tip = kin.tip_state(q, np.zeros(7))
        analytic = kin.analytic_state(tip, T_start)
        if np.max(np.abs(analytic.error)) < 1e-14:
            break
        q = q - np.linalg.pinv(analytic.J_A) @ analytic.error
    return q


def run_step_response(
    *,
    axis: str = "x",
    offset: float | None = None,
    model_error: float = 0.0,
    gains: ImpedanceGains | None = None,
    duration_s: float = 2.0,
    limits: SafetyLimits | None = None,
    gravity_error: bool = True,
) -> dict[str, Any]:
    """Release the closed loop from ``offset`` along ``axis`` and compare to eq. (22).

    ``offset`` is in m for x/y/z and rad for rx/ry/rz (defaults 0.01 m, 0.1 rad). ``model_error`` is
    the fraction by which the true arm's masses, inertias and friction exceed the controller's model;
    ``gravity_error=False`` keeps the true gravity load equal to the model's (inertia/friction error only).
    Returns the JSON-ready contract of the ``needleguide step-response`` command (module docstring).
    """
    if axis not in AXES:
        raise InvalidGuidanceInput(f"axis must be one of {', '.join(AXES)}, got {axis!r}")
    index = AXES.index(axis)
    rotational = index >= 3
    if offset is None:
        offset = DEFAULT_OFFSET_RAD if rotational else DEFAULT_OFFSET_M
    max_offset = 1.0 if rotational else 0.05
    if not (math.isfinite(offset) and offset != 0.0 and abs(offset) <= max_offset):
        raise InvalidGuidanceInput(
            f"offset must be non-zero, finite and at most {max_offset} {'rad' if rotational else 'm'}, got {offset!r}"
        )
    if not (math.isfinite(duration_s) and 0.1 <= duration_s <= 30.0):
        raise InvalidGuidanceInput(f"duration_s must be in [0.1, 30] s, got {duration_s!r}")
    gains = gains if gains is not None else ImpedanceGains()

    desc = load_mtm()
    controller_model = build_mtm_model(desc)
    q_nominal = np.radians(np.array(NOMINAL_Q_MTM_DEG))
    law = CartesianImpedance(controller_model, gains=gains, q_rest_mtm=q_nominal)
    T_target = law.kinematics.tip_pose(q_nominal)
    e0 = np.zeros(6)
    e0[index] = offset
    q_start = _displaced_start(law.kinematics, q_nominal, T_target, e0)
    plant = MtmPlant(desc, q0_mtm=q_start, model_error=model_error, gravity_error=gravity_error)
    safety = WrenchSafetyFilter(limits) if limits is not None else None

    dt = PLANT_PERIOD_S
    n = round(duration_s / dt) + 1
    t_s: Array = np.arange(n, dtype=np.float64) * dt
    e = np.empty(n)
    e_dot = np.empty(n)
    other = np.zeros(n)  # largest error on the other axes, as a fraction of the step (decoupling)
    peak_force_N = peak_torque_Nm = 0.0
    for k in range(n):
        wrench = None
        if safety is not None:
            raw = law.guidance_wrench(plant.q_mtm, plant.qd_mtm, T_target).wrench_guidance_world
            wrench = safety.apply(raw, input_stamp_s=plant.t_s, now_s=plant.t_s).wrench_world
        step = law.joint_efforts(plant.q_mtm, plant.qd_mtm, T_target, wrench_guidance_world=wrench)
        err = step.analytic.error
        e[k], e_dot[k] = err[index], step.analytic.error_dot[index]
        other[k] = np.max(np.abs(np.delete(err, index))) / abs(offset)
        peak_force_N = max(peak_force_N, float(np.linalg.norm(step.wrench_guidance_world[:3])))
        peak_torque_Nm = max(peak_torque_Nm, float(np.linalg.norm(step.wrench_guidance_world[3:])))
        if k < n - 1 and step.efforts_mtm_Nm is not None:  # joint_efforts always returns efforts
            plant.command_efforts(step.efforts_mtm_Nm)
            plant.step()

    wn_a = float(gains.natural_frequency_rad_s[index])
    zeta_a = float(gains.damping_ratio[index])
    analytic = analytic_free_response(t_s, natural_frequency=wn_a, damping_ratio=zeta_a)
    # The analytic metrics do not depend on the run's length: use a long, fine grid.
    t_long = np.linspace(0.0, 20.0 / (min(zeta_a, 1.0) * wn_a), 200_001)
    long_response = analytic_free_response(t_long, natural_frequency=wn_a, damping_ratio=zeta_a)
    overshoot_a, settling_a = second_order_metrics(t_long, long_response)
    normalised: Array = e / offset
    overshoot, settling = second_order_metrics(t_s, normalised)
    wn, zeta = _identify(e, e_dot, dt)
    tail = normalised[int(0.9 * n) :]
    return {
        "axis": axis,
        "offset": offset,
        "offset_unit": "rad" if rotational else "m",
        "model_error": model_error,
        "gravity_error": gravity_error,
        "gains": {
            "mass": float(gains.mass[index]),
            "stiffness": float(gains.stiffness[index]),
            "damping": float(gains.damping[index]),
        },
        "overshoot": overshoot,
        "settling_time_s": settling,
        "natural_frequency": wn,
        "damping_ratio": zeta,
        "analytic": {
            "overshoot": overshoot_a,
            "settling_time_s": settling_a,
            "natural_frequency": wn_a,
            "damping_ratio": zeta_a,
            "settling_time_envelope_s": 4.0 / (zeta_a * wn_a),
        },
        "max_deviation_from_analytic": float(np.max(np.abs(normalised - analytic))),
        "steady_state_error": float(np.mean(tail)),
        "max_cross_axis_error": float(np.max(other)),
        "peak_guidance_force_N": peak_force_N,
        "peak_guidance_torque_Nm": peak_torque_Nm,
        "capped": limits is not None,
        "joint_limit_events": [ev.joint_name for ev in plant.limit_events],
        "t_s": t_s.tolist(),
        "response": e.tolist(),
    }
