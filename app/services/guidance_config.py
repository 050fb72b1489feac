"""The guidance service's configuration on the bus: what a get shows, what a set may change, gains checks.

Settable: ``passivity_tank`` (bool), ``force_cap_N`` / ``torque_cap_Nm`` (positive, at most the hard caps,
and the gains in force must stay valid under them), ``teleoperation_scale`` (0, 1], which must match the
arm's (eq. 18 is latched again at the next period). All are checked before any applies; the reply comes once
the loop has put them in force (its next period), so it and any get after it show them. Gains commands are
checked by :func:`app.control.validate_gains`; a refused one is logged and counted (``gains_refused``) and
the gains in use stay.
"""

from __future__ import annotations

import dataclasses
import math
import threading
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from app.bus.schemas import ConfigValue, Gains
from app.control import GuidanceMode, ImpedanceGains, validate_gains
from app.control.guidance_cue import SetGains, SetLimits, SetScale, SetTank, cartesian_mass
from app.errors import NeedleGuideError

if TYPE_CHECKING:
    from app.services.guidance import GuidanceLoop

__all__ = ["HARD_CAPS", "SETTABLE", "Applied", "config_values", "gains_command", "set_config"]

# Config the supervisor may set (app.dashboard.settings_form): the caps at most these hard ones, which the
# dashboard also enforces; a real MTM renders a few newtons, and the guidance is a cue, not a restraint.
HARD_CAPS = {"force_cap_N": 10.0, "torque_cap_Nm": 0.5}
SETTABLE = frozenset({"passivity_tank", "teleoperation_scale", *HARD_CAPS})
# [s] a config set waits this long for the loop to put it in force, so its reply (and any get after it) shows
# the values in force; the loop takes queued commands every period, so only a stalled loop runs it out.
CONFIG_APPLY_TIMEOUT_S = 1.0


@dataclass(frozen=True, slots=True)
class Applied:
    """Set by the loop once every command queued before it is in force."""

    done: threading.Event


def _bounded(name: str, value: ConfigValue, upper: float) -> float:
    """A config number in (0, upper], else ValueError naming it."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    if not 0.0 < value <= upper:
        raise ValueError(f"{name} must be in (0, {upper:g}], got {value!r}")
    return float(value)


def config_values(loop: GuidanceLoop) -> dict[str, ConfigValue]:
    cue, machine = loop.cue, loop.machine
    g, limits = cue.law.gains, cue.limits
    return {
        "mode": cue.mode.value,
        "rate_hz": 1.0 / loop.period_s,
        "teleoperation_scale": cue.scale,
        "stale_periods": loop.ctx.settings.stale_periods,
        "mass": [float(v) for v in g.mass],
        "stiffness": [float(v) for v in g.stiffness],
        "damping": [float(v) for v in g.damping],
        "force_cap_N": limits.force_cap_N,
        "torque_cap_Nm": limits.torque_cap_Nm,
        "gains_refused": loop.gains_refused,
        "last_gains_refusal": loop.last_gains_refusal,
        "enables_refused": machine.enables_refused,
        "dropouts": machine.dropouts,
        "latched_faults": machine.latched_faults,
        "couplings": cue.couplings,
        "passivity_tank": cue.tank_on,
        "loops": loop.loops,
        "deadline_misses": loop.deadline_misses,
        "input_periods": loop.input_periods,
        "timer_periods": loop.timer_periods,
        "placement": "not applied" if loop.placement is None else loop.placement.describe(),
        **loop.gc.config_values(),
    }


def gains_command(loop: GuidanceLoop, message: Gains) -> SetGains | None:
    """The checked gains of a ``gains`` command, or None (refused: counted and logged, the gains stay)."""
    key = loop.ctx.keys.app.command("gains")
    try:
        gains = ImpedanceGains(
            mass=np.array(message.mass), stiffness=np.array(message.stiffness), damping=np.array(message.damping)
        )
        apparent = None
        if loop.cue.mode is GuidanceMode.CARTESIAN_WRENCH:
            latest = loop.inputs.mtm_js.get()
            apparent = cartesian_mass(loop.cue.law, loop.q_nominal if latest is None else latest.message.position)
        validate_gains(gains, loop.cue.limits, dt_s=loop.period_s, apparent_mass=apparent)
    except NeedleGuideError as exc:
        loop.gains_refused += 1
        loop.last_gains_refusal = str(exc)[:500]
        loop.ctx.counters.reject(key, f"gains refused, the current gains stay: {exc}")
        return None
    return SetGains(gains)


def set_config(loop: GuidanceLoop, values: Mapping[str, ConfigValue]) -> dict[str, ConfigValue]:
    """Check ``values`` (module docstring), queue them for the loop and reply with what is in force."""
    unknown = sorted(set(values) - SETTABLE)
    if unknown:
        raise ValueError(f"cannot set {unknown} here; settable: {sorted(SETTABLE)} (gains: command/gains)")
    if "passivity_tank" in values and not isinstance(values["passivity_tank"], bool):
        raise ValueError("passivity_tank must be true or false")
    caps = {k: _bounded(k, values[k], HARD_CAPS[k]) for k in HARD_CAPS if k in values}
    limits = dataclasses.replace(loop.cue.limits, **caps) if caps else None
    if limits is not None:
        try:
            validate_gains(loop.cue.law.gains, limits, dt_s=loop.period_s)
        except NeedleGuideError as exc:
            raise ValueError(f"the gains in force do not fit those caps: {exc}") from exc
    scale = values.get("teleoperation_scale")
    scale_set = None if scale is None else SetScale(_bounded("teleoperation_scale", scale, 1.0))
    if "passivity_tank" in values:
        loop.commands.put(SetTank(bool(values["passivity_tank"])))
    if limits is not None:
        loop.commands.put(SetLimits(limits))
    if scale_set is not None:
        loop.commands.put(scale_set)
    applied = Applied(threading.Event())
    loop.commands.put(applied)
    if applied.done.wait(CONFIG_APPLY_TIMEOUT_S):
        return config_values(loop)
    loop.ctx.log.warning("config %s queued, not yet in force after %.1f s", dict(values), CONFIG_APPLY_TIMEOUT_S)
    return {**config_values(loop), **values}
