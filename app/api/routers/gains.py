"""``/api/v1/gains``: read (any role) and set (``set_gains``: the supervisor only, :mod:`app.permissions`).

A request is checked here as the guidance service would (:func:`app.control.validate_gains` at its rate
and caps), so an unstable or over-cap set is refused with the reason at once; the guidance checks again
(it alone knows its mode's apparent mass) and the front door reports its verdict from its configuration.
"""

from __future__ import annotations

import time
from typing import Annotated

import numpy as np
from fastapi import APIRouter, Depends

from app.api.auth import Principal
from app.api.deps import Ctx, ReadPrincipal, command
from app.api.errors import ServiceUnavailable, Unprocessable
from app.api.models import GainsIn, GainsOut
from app.bus.schemas import Config, Gains
from app.control.gains import ImpedanceGains
from app.control.safety import SafetyLimits, validate_gains

router = APIRouter(prefix="/gains", tags=["gains"])
POLL_S = 0.05
# The guidance service's working errors (app.sim.episode.EPISODE_SAFETY): 30 mm and 0.1 rad.
MAX_ERROR_M = 0.03
MAX_ERROR_RAD = 0.1


def _floats(config: Config, name: str) -> list[float]:
    value = config.values.get(name)
    if not isinstance(value, list):
        raise ServiceUnavailable(f"the guidance configuration has no {name}")
    return [float(v) for v in value]


def _number(config: Config, name: str) -> float | None:
    value = config.values.get(name)
    return float(value) if isinstance(value, int | float) and not isinstance(value, bool) else None


def _out(config: Config, *, confirmed: bool = True) -> GainsOut:
    gains = ImpedanceGains(
        mass=np.array(_floats(config, "mass")),
        stiffness=np.array(_floats(config, "stiffness")),
        damping=np.array(_floats(config, "damping")),
    )
    refused = config.values.get("gains_refused")
    return GainsOut(
        mass=gains.mass.tolist(),
        stiffness=gains.stiffness.tolist(),
        damping=gains.damping.tolist(),
        natural_frequency_rad_s=gains.natural_frequency_rad_s.tolist(),
        damping_ratio=gains.damping_ratio.tolist(),
        force_cap_N=_number(config, "force_cap_N"),
        torque_cap_Nm=_number(config, "torque_cap_Nm"),
        gains_refused=refused if isinstance(refused, int) and not isinstance(refused, bool) else None,
        confirmed=confirmed,
    )


def _guidance(ctx: Ctx) -> Config:
    config = ctx.bus.config("guidance")
    if config is None:
        raise ServiceUnavailable("the guidance service is not on the bus")
    return config


@router.get("")
def get_gains(ctx: Ctx, _who: ReadPrincipal) -> GainsOut:
    config = _guidance(ctx)
    out = _out(config)
    ctx.attempts.note_gains(out.mass, out.stiffness, out.damping)
    return out


@router.put("")
def set_gains(body: GainsIn, ctx: Ctx, _who: Annotated[Principal, Depends(command("set_gains"))]) -> GainsOut:
    gains = ImpedanceGains(mass=np.array(body.mass), stiffness=np.array(body.stiffness), damping=np.array(body.damping))
    config = ctx.bus.config("guidance")
    force_cap = _number(config, "force_cap_N") if config else None
    torque_cap = _number(config, "torque_cap_Nm") if config else None
    rate_hz = _number(config, "rate_hz") if config else None
    limits = SafetyLimits(
        force_cap_N=force_cap or SafetyLimits.force_cap_N,
        torque_cap_Nm=torque_cap or SafetyLimits.torque_cap_Nm,
        max_error_m=MAX_ERROR_M,
        max_error_rad=MAX_ERROR_RAD,
    )
    validate_gains(gains, limits, dt_s=1.0 / (rate_hz or 1000.0))  # InvalidGain -> 422 with the reason
    if config is None:
        raise ServiceUnavailable("the guidance service is not on the bus; gains not sent")
    refused_before = config.values.get("gains_refused", 0)
    message = Gains(
        stamp=time.time(),
        mass=tuple(body.mass),  # type: ignore[arg-type]  # six values, checked by GainsIn
        stiffness=tuple(body.stiffness),  # type: ignore[arg-type]
        damping=tuple(body.damping),  # type: ignore[arg-type]
    )
    if not ctx.bus.send("gains", message):
        raise ServiceUnavailable("the guidance service does not subscribe to gains")
    deadline = time.monotonic() + ctx.api.confirm_timeout_s
    latest = config
    while time.monotonic() < deadline:
        time.sleep(POLL_S)
        latest = ctx.bus.config("guidance", timeout_s=1.0) or latest
        if latest.values.get("gains_refused", 0) != refused_before:
            raise Unprocessable(f"the guidance refused the gains: {latest.values.get('last_gains_refusal')}")
        if all(np.allclose(_floats(latest, k), getattr(body, k)) for k in ("mass", "stiffness", "damping")):
            ctx.attempts.note_gains(body.mass, body.stiffness, body.damping)
            return _out(latest)
    return _out(latest, confirmed=False)
