"""Pure analysis of recorded guidance states: how many periods until the cue was zero, seq gaps, caps.

Everything is counted from the messages themselves: a :class:`~app.bus.schemas.GuidanceState` carries
its ``seq`` (+1 per guidance period), its ``stamp`` (wall clock when the command went out) and
``stats.input_stamp`` (header stamp of the MTM state that period used). The periods are those of the
watched MTM stream (``rate_hz``). No bus, no clock: testable on synthetic states.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from app.bus.schemas import GuidanceState
from app.control.guidance_machine import FaultKind

__all__ = [
    "TripFigures",
    "cap_excess",
    "force_N",
    "is_zero_cue",
    "seq_gaps",
    "torque_Nm",
    "trip_after",
]


def force_N(state: GuidanceState) -> float:
    """|f| of the commanded tip wrench [N]."""
    return math.sqrt(sum(v * v for v in state.wrench[:3]))


def torque_Nm(state: GuidanceState) -> float:
    return math.sqrt(sum(v * v for v in state.wrench[3:]))


# The faults of an input gap: a dropout zeroes the cue first; a longer gap, or the driver's death, latches.
INPUT_GAP_KINDS = frozenset({FaultKind.DROPOUT, FaultKind.WATCHDOG, FaultKind.DRIVER_LOST})


def is_latched(state: GuidanceState) -> bool:
    """A fault that needs an explicit enable (``GuidanceState.fault_kind``)."""
    return state.fault_kind is not None and FaultKind(state.fault_kind).latched


def is_kind(state: GuidanceState, kinds: frozenset[FaultKind]) -> bool:
    return state.fault_kind is not None and FaultKind(state.fault_kind) in kinds


def is_zero_cue(state: GuidanceState) -> bool:
    """The period commanded exactly no guidance wrench."""
    return all(v == 0.0 for v in state.wrench)


def seq_gaps(states: Sequence[GuidanceState]) -> int:
    """States missing between consecutive received ones (lost on the way to the probe)."""
    return int(sum(max(0, b.seq - a.seq - 1) for a, b in itertools.pairwise(states)))


def cap_excess(states: Sequence[GuidanceState]) -> tuple[float, float]:
    """Largest (|f| - force cap [N], |tau| - torque cap [N·m]) over the states; <= 0 when the caps held."""
    if not states:
        return (-math.inf, -math.inf)
    f = max(force_N(s) - s.force_cap_N for s in states)
    t = max(torque_Nm(s) - s.torque_cap_Nm for s in states)
    return f, t


@dataclass(frozen=True)
class TripFigures:
    """How the guidance reacted to its input stream stopping at wall time ``t_fault``.

    ``periods_after_first_missing``: from the first MTM sample that never came (due one period after the
    last one the guidance used) to the start of the guidance period that commanded zero (its stamp minus its
    ``stats.compute_s``: when the watchdog looked), in MTM periods; ``..._to_publish`` ends at the state's
    stamp instead (adds the period's own work: the hold command, the log line).
    ``last_sample_age_periods``: age of the last used sample when the cue went to zero (the watchdog's
    rule trips above ``stale_periods``). ``guidance_periods_on_last_sample``: guidance periods (by seq)
    from the first that used that sample to the zero-cue one. ``lost_before_trip``: states missing
    (seq gaps) in that window, so the figures are upper bounds when it is not zero.
    """

    engaged_before: bool
    first_zero_seq: int
    first_zero_stamp: float
    fault: str
    last_input_stamp: float
    periods_after_first_missing: float
    periods_after_first_missing_to_publish: float
    last_sample_age_periods: float
    guidance_periods_on_last_sample: int
    lost_before_trip: int
    nonzero_after_trip: int
    stale_cue_periods: int  # periods that started with the last sample older than the limit and still pulled
    transport_periods: float  # median delay from a sample's stamp to the start of the first period using it
    periods_after_first_missing_net: float  # periods_after_first_missing less transport_periods


def _period_start(state: GuidanceState) -> float:
    """When the period that published ``state`` began (its stamp minus its own work)."""
    return state.stamp - (state.stats.compute_s if state.stats is not None else 0.0)


def trip_after(
    states: Sequence[GuidanceState],
    t_fault: float,
    rate_hz: float,
    *,
    kinds: frozenset[FaultKind] = INPUT_GAP_KINDS,
    stale_periods: float = 3.0,
) -> TripFigures | None:
    """The first zero-cue state whose fault is of ``kinds`` (an input gap's) and that follows the last state
    stamped before ``t_fault``; None if there is none in ``states`` (ordered by arrival)."""
    ordered = sorted(states, key=lambda s: s.seq)
    before = [s for s in ordered if s.stamp < t_fault]
    engaged = bool(before) and before[-1].enabled and not is_zero_cue(before[-1])
    start_seq = before[-1].seq if before else -1
    trip = next(
        (s for s in ordered if s.seq > start_seq and is_zero_cue(s) and is_kind(s, kinds) and not s.enabled),
        None,
    )
    if trip is None:
        return None
    used = [s for s in ordered if s.seq < trip.seq and s.stats is not None and s.stats.input_stamp is not None]
    if not used:
        return None
    last_input = max(s.stats.input_stamp for s in used if s.stats and s.stats.input_stamp is not None)
    first_on_last = min(s.seq for s in used if s.stats and s.stats.input_stamp == last_input)
    window = [s for s in ordered if first_on_last <= s.seq <= trip.seq]
    after = [s for s in ordered if s.seq > trip.seq]
    start = _period_start(trip)
    # The watchdog judges arrival, the stamps say publication: the difference is the samples' trip over the bus,
    # measured on the fresh samples before the fault (the first period that used each).
    first_use: dict[float, GuidanceState] = {}
    for s in used:
        if s.stats is not None and s.stats.input_stamp is not None and s.stats.input_stamp not in first_use:
            first_use[s.stats.input_stamp] = s
    trips = [_period_start(s) - stamp for stamp, s in sorted(first_use.items())[-200:-1]]
    transport_s = float(np.median(trips)) if trips else 0.0
    # one period of slack on the sample's age (the loop's sampling) besides its trip over the bus
    limit_s = (stale_periods + 1.0) / rate_hz + max(0.0, transport_s)
    stale_cue = sum(1 for s in window if not is_zero_cue(s) and _period_start(s) - last_input > limit_s)
    return TripFigures(
        engaged_before=engaged,
        first_zero_seq=trip.seq,
        first_zero_stamp=trip.stamp,
        fault=trip.fault or "",
        last_input_stamp=last_input,
        periods_after_first_missing=(start - last_input) * rate_hz - 1.0,
        periods_after_first_missing_to_publish=(trip.stamp - last_input) * rate_hz - 1.0,
        last_sample_age_periods=(trip.stamp - last_input) * rate_hz,
        guidance_periods_on_last_sample=trip.seq - first_on_last,
        lost_before_trip=seq_gaps(window),
        nonzero_after_trip=sum(1 for s in after if not is_zero_cue(s)),
        stale_cue_periods=stale_cue,
        transport_periods=transport_s * rate_hz,
        periods_after_first_missing_net=(start - last_input - max(0.0, transport_s)) * rate_hz - 1.0,
    )


def percentiles(values: Sequence[float]) -> dict[str, float | int | None]:
    """p50/p99/p999/max/count of ``values`` (None when empty)."""
    if not values:
        return {"p50": None, "p99": None, "p999": None, "max": None, "count": 0}
    arr = np.asarray(values, dtype=float)
    return {
        "p50": float(np.quantile(arr, 0.5)),
        "p99": float(np.quantile(arr, 0.99)),
        "p999": float(np.quantile(arr, 0.999)),
        "max": float(arr.max()),
        "count": len(values),
    }
