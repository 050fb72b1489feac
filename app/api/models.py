"""Request and response bodies of the REST API: strict, finite, bounded, whatever a page sends."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from app.control.gains import DAMPING_BOUNDS, MASS_BOUNDS, STIFFNESS_BOUNDS

__all__ = [
    "AcceptResult",
    "AttemptEnd",
    "AttemptStart",
    "GainsIn",
    "GainsOut",
    "ScenarioChoice",
    "ScenarioSwitched",
]

_STRICT = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)
UserName = Annotated[str, Field(pattern=r"^[A-Za-z0-9_.\-]{1,64}$")]
ScenarioName = Annotated[str, Field(pattern=r"^[A-Za-z0-9_\-]{1,64}$")]


Six = Field(min_length=6, max_length=6, description="axes [x, y, z, rx, ry, rz]")
# [kg, kg·m²], [N/m, N·m/rad], [N·s/m, N·m·s/rad]
Masses = Annotated[list[Annotated[float, Field(gt=MASS_BOUNDS[0], le=MASS_BOUNDS[1])]], Six]
Stiffnesses = Annotated[list[Annotated[float, Field(gt=STIFFNESS_BOUNDS[0], le=STIFFNESS_BOUNDS[1])]], Six]
Dampings = Annotated[list[Annotated[float, Field(gt=DAMPING_BOUNDS[0], le=DAMPING_BOUNDS[1])]], Six]


class GainsIn(BaseModel):
    """Diagonal impedance gains M_m, K_p, K_d of eq. (22); the bounds of :class:`~app.control.gains.ImpedanceGains`."""

    model_config = _STRICT  # strict still takes 100 for 100.0, but never "100" or true

    mass: Masses
    stiffness: Stiffnesses
    damping: Dampings


class GainsOut(BaseModel):
    mass: list[float]
    stiffness: list[float]
    damping: list[float]
    natural_frequency_rad_s: list[float]
    damping_ratio: list[float]
    force_cap_N: float | None
    torque_cap_Nm: float | None
    gains_refused: int | None
    confirmed: bool = True  # PUT: the guidance service reports these gains in force


class ScenarioChoice(BaseModel):
    model_config = _STRICT

    name: ScenarioName


class ScenarioSwitched(BaseModel):
    scenario: str
    confirmed: bool  # the optimiser reports it loaded


class AttemptStart(BaseModel):
    model_config = _STRICT

    trainee: UserName | None = None  # a supervisor may start one for a named trainee; a trainee only for self


class AttemptEnd(BaseModel):
    model_config = _STRICT

    status: Literal["abandoned"] = "abandoned"


class AcceptResult(BaseModel):
    attempt_id: int
    grasp: dict[str, Any]
    stitch: dict[str, Any] | None
