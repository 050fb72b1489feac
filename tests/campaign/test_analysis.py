"""The period counting of the campaign on synthetic guidance states (no bus)."""

from __future__ import annotations

import pytest

from app.bus.schemas import GuidanceState, LoopStats
from app.campaign.analysis import cap_excess, seq_gaps, trip_after

RATE_HZ = 1000.0
CAP = 3.0


def _state(
    seq: int, stamp: float, *, force: float, input_stamp: float | None, kind: str | None = None
) -> GuidanceState:
    stats = LoopStats(latency_s=None, compute_s=0.0, loops=seq, deadline_misses=0, rejected=0, input_stamp=input_stamp)
    return GuidanceState(
        stamp=stamp, seq=seq, enabled=kind is None, fault=None if kind is None else f"test: {kind}", fault_kind=kind,
        wrench=(force, 0.0, 0.0, 0.0, 0.0, 0.0),
        distance_m=0.01, force_cap_N=CAP, torque_cap_Nm=0.1, stats=stats,
    )  # fmt: skip


def _stream(last_sample_s: float, trip_after_periods: int, *, lost: tuple[int, ...] = ()) -> list[GuidanceState]:
    """1 kHz states using samples stamped each period until ``last_sample_s``, then the same sample, then a
    dropout's zero-cue state ``trip_after_periods`` periods after the last sample."""
    states, seq = [], 0
    t = last_sample_s - 0.010
    while t <= last_sample_s + 1e-9:
        states.append(_state(seq, t + 0.0003, force=1.0, input_stamp=t))
        seq, t = seq + 1, t + 1e-3
    for k in range(1, trip_after_periods):
        states.append(_state(seq, last_sample_s + k * 1e-3 + 0.0003, force=1.0, input_stamp=last_sample_s))
        seq += 1
    states.append(
        _state(
            seq,
            last_sample_s + trip_after_periods * 1e-3 + 0.0003,
            force=0.0,
            input_stamp=None,
            kind="dropout",
        )
    )
    return [s for s in states if s.seq not in lost]


def test_periods_are_counted_from_the_stamps_of_the_last_used_sample() -> None:
    states = _stream(100.0, 4)
    trip = trip_after(states, t_fault=100.0005, rate_hz=RATE_HZ)
    assert trip is not None and trip.engaged_before
    assert trip.last_sample_age_periods == pytest.approx(4.3, abs=1e-6)
    assert trip.periods_after_first_missing == pytest.approx(3.3, abs=1e-6)  # compute_s 0 in these states
    assert trip.periods_after_first_missing_to_publish == pytest.approx(3.3, abs=1e-6)
    assert trip.guidance_periods_on_last_sample == 4
    assert trip.lost_before_trip == 0 and trip.nonzero_after_trip == 0 and trip.stale_cue_periods == 0
    assert trip.transport_periods == pytest.approx(0.3, abs=1e-6)  # each sample used 0.3 ms after its stamp
    assert trip.periods_after_first_missing_net == pytest.approx(3.0, abs=1e-6)


def test_a_trip_before_the_fault_is_not_taken_for_the_reaction() -> None:
    states = _stream(100.0, 4)
    assert trip_after(states, t_fault=200.0, rate_hz=RATE_HZ) is None  # nothing tripped after t_fault


def test_lost_states_are_reported_and_a_late_trip_shows() -> None:
    states = _stream(100.0, 9, lost=(13,))
    trip = trip_after(states, t_fault=100.0005, rate_hz=RATE_HZ)
    assert trip is not None
    assert trip.periods_after_first_missing == pytest.approx(8.3, abs=1e-6)
    assert trip.lost_before_trip == 1
    assert trip.stale_cue_periods == 4  # pulled 5.3 ... 8.3 periods after the last sample (limit 3 + 1 + 0.3)


def test_seq_gaps_and_cap_excess() -> None:
    states = [_state(0, 1.0, force=1.0, input_stamp=1.0), _state(3, 1.0, force=CAP + 0.5, input_stamp=1.0)]
    assert seq_gaps(states) == 2
    assert cap_excess(states)[0] == pytest.approx(0.5)


def test_the_reaction_ends_when_the_zeroing_period_started_not_when_its_state_went_out() -> None:
    states = _stream(100.0, 4)
    last = states[-1]
    slow = last.model_copy(
        update={"stamp": last.stamp + 0.002, "stats": last.stats.model_copy(update={"compute_s": 0.002})}
    )  # type: ignore[union-attr]
    trip = trip_after([*states[:-1], slow], t_fault=100.0005, rate_hz=RATE_HZ)
    assert trip is not None
    assert trip.periods_after_first_missing == pytest.approx(3.3, abs=1e-6)
    assert trip.periods_after_first_missing_to_publish == pytest.approx(5.3, abs=1e-6)


@pytest.mark.parametrize(("realtime", "allowed"), [(True, 4.0), (False, 5.0)])
def test_the_trip_rule_allows_one_more_period_of_wake_up_only_off_real_time(realtime: bool, allowed: float) -> None:
    from app.campaign.faults import _trip_rule
    from app.campaign.rig import RigOptions

    opts = RigOptions(state_rate_hz=250.0, guidance_rate_hz=250.0, stale_periods=3, realtime=realtime)
    assert _trip_rule(opts) == allowed
    # A guidance loop 4x the MTM rate sees a stale input within a quarter MTM period.
    assert _trip_rule(RigOptions(state_rate_hz=250.0, guidance_rate_hz=1000.0, realtime=True)) == 3.25
