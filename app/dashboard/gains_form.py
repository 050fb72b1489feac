"""The gains form: six numbers from a browser (M, K_p, K_d for the translational and the rotational axis
group) checked on the server exactly as the guidance service checks a gains command.

Whatever the page allowed, :func:`gains_from_form` refuses anything that is not a finite real number
(NaN, inf, strings, bools), then :class:`~app.control.gains.ImpedanceGains` applies its bounds and
:func:`~app.control.safety.validate_gains` refuses gains whose sampled loop (eq. 22 at the guidance
rate) is unstable or whose spring exceeds the force/torque cap at the working error.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

import numpy as np

from app.control.gains import ImpedanceGains
from app.control.safety import SafetyLimits, validate_gains
from app.dashboard.errors import DashboardError

__all__ = ["FIELDS", "GROUPS", "Derived", "derived", "form_from_gains", "gains_from_form", "validated_gains"]

Group = Literal["trans", "rot"]
GROUPS: tuple[Group, ...] = ("trans", "rot")
# Form field -> (quantity, group, unit)
FIELDS: dict[str, tuple[str, Group, str]] = {
    "M_trans": ("mass", "trans", "kg"),
    "Kp_trans": ("stiffness", "trans", "N/m"),
    "Kd_trans": ("damping", "trans", "N·s/m"),
    "M_rot": ("mass", "rot", "kg·m²"),
    "Kp_rot": ("stiffness", "rot", "N·m/rad"),
    "Kd_rot": ("damping", "rot", "N·m·s/rad"),
}


@dataclass(frozen=True)
class Derived:
    """Eq. 22 per axis group: natural frequency omega_n = sqrt(K_p/M) and damping ratio zeta."""

    natural_frequency_rad_s: dict[Group, float]
    damping_ratio: dict[Group, float]


def _number(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise DashboardError(f"{name} must be a number, got {type(value).__name__}")
    number = float(value)
    if not math.isfinite(number):
        raise DashboardError(f"{name} must be finite, got {number!r}")
    return number


def gains_from_form(values: Mapping[str, object]) -> ImpedanceGains:
    """Six form values -> diagonal gains (translational group on x, y, z; rotational on rx, ry, rz)."""
    missing = sorted(set(FIELDS) - set(values))
    extra = sorted(set(values) - set(FIELDS))
    if missing or extra:
        raise DashboardError(f"gains form needs exactly {sorted(FIELDS)}; missing {missing}, unknown {extra}")
    arrays: dict[str, list[float]] = {"mass": [0.0] * 6, "stiffness": [0.0] * 6, "damping": [0.0] * 6}
    for name, (quantity, group, _unit) in FIELDS.items():
        number = _number(name, values[name])
        axes = range(3) if group == "trans" else range(3, 6)
        for axis in axes:
            arrays[quantity][axis] = number
    return ImpedanceGains(**{k: np.array(v) for k, v in arrays.items()})


def validated_gains(values: Mapping[str, object], *, limits: SafetyLimits, dt_s: float) -> ImpedanceGains:
    """:func:`gains_from_form` then :func:`validate_gains`; raises DashboardError or InvalidGain."""
    return validate_gains(gains_from_form(values), limits, dt_s=dt_s)


def form_from_gains(gains: ImpedanceGains) -> dict[str, float]:
    """The form values of gains (each group shown by its first axis)."""
    out: dict[str, float] = {}
    for name, (quantity, group, _unit) in FIELDS.items():
        out[name] = float(getattr(gains, quantity)[0 if group == "trans" else 3])
    return out


def derived(gains: ImpedanceGains) -> Derived:
    wn, zeta = gains.natural_frequency_rad_s, gains.damping_ratio
    return Derived({"trans": float(wn[0]), "rot": float(wn[3])}, {"trans": float(zeta[0]), "rot": float(zeta[3])})
