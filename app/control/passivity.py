"""Energy tank that keeps the guidance passive over a delayed link (10–50 ms measurement to command).

The tank sits next to the MTM, in the 1 kHz loop that applies the wrench, and sees the current tip
twist. Each period the power the (delayed) guidance wrench would inject into the arm is P = w · twist:

- P <= 0 (the guidance brakes the hand or the hand stretches the spring): the tank stores -P dt,
  up to ``max_J`` (a full tank spills, which bounds what it can give back);
- P > 0: the tank pays P dt if it holds that much; otherwise the wrench is scaled by
  alpha = E / (P dt) < 1, which empties the tank exactly.

So E_{k+1} = E_k - alpha P dt >= 0 at every step, by construction, and the net energy the guidance
puts into the arm never exceeds ``initial_J``. Passivity alone still allows a sustained limit cycle
fed by energy the delayed damper took back, so when the tank runs below ``low_J`` a local damper on
the current (undelayed) twist fades in, -(1 - E/low_J) D twist; its dissipation is not credited to the
tank, so the oscillation loses energy and dies instead of circulating (a passivity controller in the
sense of Hannaford and Ryu).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from app.control.errors import InvalidLimit
from app.kinematics.se3 import Array

__all__ = ["EnergyTank", "TankConfig"]


@dataclass(frozen=True)
class TankConfig:
    """Tank energies [J] and the local damper [N·s/m, N·m·s/rad].

    10 mJ holds twice the spring energy of a 1 cm offset at K_p = 100 N/m (½ K_p e² = 5 mJ); a
    20 mJ ceiling bounds what a full tank can return. The local damper (10 N·s/m, 1e-4 N·m·s/rad) is
    stable at 1 kHz on the MTM's own inertia (about 0.6 kg and 1e-5 kg·m² at the wrist).
    """

    initial_J: float = 0.01
    max_J: float = 0.02
    low_J: float = 0.005
    damping_N_s_per_m: float = 10.0
    damping_Nm_s_per_rad: float = 1e-4

    def __post_init__(self) -> None:
        for name in ("max_J", "low_J", "damping_N_s_per_m", "damping_Nm_s_per_rad"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise InvalidLimit(f"{name} = {value!r}: must be positive and finite")
        if not (math.isfinite(self.initial_J) and 0.0 <= self.initial_J <= self.max_J):
            raise InvalidLimit(f"initial_J = {self.initial_J!r}: must be in [0, max_J = {self.max_J}]")
        if self.low_J > self.max_J:
            raise InvalidLimit(f"low_J = {self.low_J!r}: must not exceed max_J = {self.max_J}")


class EnergyTank:
    """Scale a tip wrench so the energy it injects never exceeds the tank's content."""

    def __init__(self, config: TankConfig | None = None) -> None:
        self.config = config if config is not None else TankConfig()
        self.energy_J = self.config.initial_J
        self._damping = np.array([self.config.damping_N_s_per_m] * 3 + [self.config.damping_Nm_s_per_rad] * 3)

    def apply(self, wrench_world: Array, twist_world: Array, dt_s: float) -> Array:
        """The wrench [N, N·m] to apply over the next ``dt_s`` at the measured tip twist [m/s, rad/s]."""
        w = np.asarray(wrench_world, dtype=float)
        twist = np.asarray(twist_world, dtype=float)
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(twist)) and math.isfinite(dt_s) and dt_s > 0.0):
            return np.zeros(6)
        energy_out = float(w @ twist) * dt_s
        if energy_out <= 0.0:
            self.energy_J = min(self.energy_J - energy_out, self.config.max_J)
            out = w.copy()
        elif energy_out <= self.energy_J:
            self.energy_J -= energy_out
            out = w.copy()
        else:
            out = (self.energy_J / energy_out) * w
            self.energy_J = 0.0
        if self.energy_J < self.config.low_J:
            out = out - (1.0 - self.energy_J / self.config.low_J) * self._damping * twist
        return out
