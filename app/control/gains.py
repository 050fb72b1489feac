"""Impedance gains M_m, K_p, K_d of eqs. (21)–(22): diagonal, one entry per task axis
[x, y, z, rx, ry, rz]. Translational entries are in kg, N/m, N·s/m; rotational in kg·m², N·m/rad,
N·m·s/rad (the rotational axes are the rotation-vector error of :mod:`app.kinematics.mtm`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from app.control.errors import InvalidGain
from app.kinematics.se3 import Array

__all__ = [
    "DAMPING_BOUNDS",
    "MASS_BOUNDS",
    "STIFFNESS_BOUNDS",
    "TABLE_I_DAMPING",
    "TABLE_I_MASS",
    "TABLE_I_STIFFNESS",
    "ImpedanceGains",
]

# Table I of the paper: M_m = diag(1.5), K_p = diag(100), K_d = diag(20) on all six axes.
TABLE_I_MASS = 1.5
TABLE_I_STIFFNESS = 100.0
TABLE_I_DAMPING = 20.0

# Sanity bounds (open below at 0): an MTM rendering heavier than 50 kg, stiffer than 10 kN/m or more
# damped than 1 kN·s/m is outside anything a haptic master can display; such numbers are typos.
MASS_BOUNDS = (1e-3, 50.0)
STIFFNESS_BOUNDS = (0.0, 1e4)
DAMPING_BOUNDS = (0.0, 1e3)


def _six(name: str, values: ArrayLike, bounds: tuple[float, float], unit: str) -> Array:
    arr = np.array(values, dtype=float)
    if arr.ndim == 0:
        arr = np.full(6, float(arr))
    if arr.shape != (6,):
        raise InvalidGain(f"{name} must be a scalar or 6 values [x, y, z, rx, ry, rz], got shape {arr.shape}")
    lo, hi = bounds
    for i, value in enumerate(arr):
        if not math.isfinite(value) or value <= lo or value > hi:
            raise InvalidGain(f"{name}[{i}] = {value!r} {unit}: must be finite, greater than {lo:g} and at most {hi:g}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class ImpedanceGains:
    """Diagonal M_m, K_p, K_d (eq. 22); defaults are the paper's Table I."""

    mass: Array = field(default_factory=lambda: np.full(6, TABLE_I_MASS))
    stiffness: Array = field(default_factory=lambda: np.full(6, TABLE_I_STIFFNESS))
    damping: Array = field(default_factory=lambda: np.full(6, TABLE_I_DAMPING))

    def __post_init__(self) -> None:
        object.__setattr__(self, "mass", _six("mass", self.mass, MASS_BOUNDS, "kg | kg·m²"))
        object.__setattr__(self, "stiffness", _six("stiffness", self.stiffness, STIFFNESS_BOUNDS, "N/m | N·m/rad"))
        object.__setattr__(self, "damping", _six("damping", self.damping, DAMPING_BOUNDS, "N·s/m | N·m·s/rad"))

    @classmethod
    def uniform(cls, *, mass: float, stiffness: float, damping: float) -> ImpedanceGains:
        return cls(mass=np.full(6, mass), stiffness=np.full(6, stiffness), damping=np.full(6, damping))

    @property
    def natural_frequency_rad_s(self) -> Array:
        """omega_n = sqrt(K_p / M_m) per axis (eq. 22)."""
        return np.sqrt(self.stiffness / self.mass)

    @property
    def damping_ratio(self) -> Array:
        """zeta = K_d / (2 sqrt(K_p M_m)) per axis (eq. 22)."""
        return self.damping / (2.0 * np.sqrt(self.stiffness * self.mass))
