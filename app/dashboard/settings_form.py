"""The system settings a supervisor changes from the dashboard, each owned by one service's configuration.

Each field maps to ``(service, key)`` of that service's ``needleguide/config/<service>/set`` queryable:
the force and torque caps of the guidance, the motion (teleoperation) scale of the simulated dVRK and of
the guidance's eq. 18 mapping (both: they must agree, or the target the guidance pulls towards is not the
grasp the PSM reaches), and the optimiser's H (stitch samples N, the weights of eqs. 8-10). Values from the
browser are checked here first (a number, finite, in range: the page's own limits are not trusted), then by
the service itself, which may refuse with its own reason.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

from app.dashboard.errors import DashboardError

__all__ = ["SETTINGS", "SettingField", "settings_requests"]

Service = Literal["guidance", "optimiser", "sim"]


@dataclass(frozen=True)
class SettingField:
    label: str
    targets: tuple[tuple[Service, str], ...]  # every (service, config key) the value is set on
    lower: float
    upper: float
    integer: bool = False
    lower_open: bool = False  # the lower bound itself is not allowed
    step: float = 0.01


SETTINGS: Mapping[str, SettingField] = {
    "force_cap_N": SettingField("Force cap [N]", (("guidance", "force_cap_N"),), 0.0, 10.0, lower_open=True),
    "torque_cap_Nm": SettingField(
        "Torque cap [N·m]", (("guidance", "torque_cap_Nm"),), 0.0, 0.5, lower_open=True, step=0.001
    ),
    "motion_scale": SettingField(
        "Motion scale (PSM/MTM)",
        (("sim", "teleoperation_scale"), ("guidance", "teleoperation_scale")),
        0.0,
        1.0,
        lower_open=True,
    ),
    "samples": SettingField("Stitch samples N", (("optimiser", "samples"),), 5, 1001, integer=True, step=1),
    "joint_limit_lambda": SettingField(
        "Joint-limit weight (lambda, eq. 9)", (("optimiser", "joint_limit_lambda"),), 0.0, 1000.0, lower_open=True
    ),
    "manipulability_weight": SettingField(
        "Dexterity weight (w_s, eq. 8)", (("optimiser", "manipulability_weight"),), 0.0, 1000.0
    ),
}


def _checked(name: str, value: object) -> float | int:
    spec = SETTINGS[name]
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise DashboardError(f"{spec.label} must be a finite number, got {value!r}")
    if spec.integer:
        if float(value) != int(value):
            raise DashboardError(f"{spec.label} must be a whole number, got {value!r}")
        value = int(value)
    too_low = value <= spec.lower if spec.lower_open else value < spec.lower
    if too_low or value > spec.upper:
        bracket = "(" if spec.lower_open else "["
        raise DashboardError(f"{spec.label} must be in {bracket}{spec.lower:g}, {spec.upper:g}], got {value!r}")
    return value if spec.integer else float(value)


def settings_requests(changed: Mapping[str, object]) -> dict[Service, dict[str, float | int]]:
    """The config ``set`` requests, per service, for the changed fields; DashboardError names the first
    field that is not acceptable (nothing is sent then)."""
    unknown = sorted(set(changed) - set(SETTINGS))
    if unknown:
        raise DashboardError(f"unknown settings {unknown}")
    requests: dict[Service, dict[str, float | int]] = {}
    for name, raw in changed.items():
        value = _checked(name, raw)
        for service, key in SETTINGS[name].targets:
            requests.setdefault(service, {})[key] = value
    return requests
