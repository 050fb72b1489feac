"""Freshness: a stream is stale once its newest sample is older than N periods (3 by default)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from app.bus.errors import InvalidRate
from app.bus.watchdog import FreshnessMonitor, FreshnessWatchdog, StreamSpec


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_trips_after_three_periods_not_before() -> None:
    clock = FakeClock()
    monitor = FreshnessMonitor(1000.0, clock=clock)  # 1 kHz: stale after 3 ms
    monitor.mark()
    clock.t += 0.0029
    assert not monitor.is_stale()
    clock.t += 0.0002  # 3.1 ms
    assert monitor.is_stale()
    monitor.mark()
    assert not monitor.is_stale()
    assert monitor.age_s() == 0.0


def test_never_seen_is_stale_and_reset_forgets() -> None:
    clock = FakeClock()
    monitor = FreshnessMonitor(100.0, clock=clock)
    assert monitor.is_stale()
    assert monitor.age_s() == math.inf
    monitor.mark()
    assert not monitor.is_stale()
    monitor.reset()
    assert monitor.is_stale()


def test_an_older_mark_does_not_refresh() -> None:
    monitor = FreshnessMonitor(100.0, clock=FakeClock())
    monitor.mark(10.0)
    monitor.mark(5.0)  # a late callback with an earlier arrival time
    assert monitor.age_s(10.0) == 0.0


@given(rate=st.floats(1.0, 10_000.0), periods=st.floats(1.0, 10.0), age_factor=st.floats(0.0, 20.0))
def test_stale_iff_older_than_periods(rate: float, periods: float, age_factor: float) -> None:
    monitor = FreshnessMonitor(rate, periods=periods, clock=FakeClock())
    monitor.mark(0.0)
    age = age_factor / rate
    assert monitor.is_stale(age) == (age > periods / rate)


@pytest.mark.parametrize(("rate", "periods"), [(0.0, 3.0), (-1.0, 3.0), (math.nan, 3.0), (100.0, 0.0), (math.inf, 3.0)])
def test_bad_rates_are_refused(rate: float, periods: float) -> None:
    with pytest.raises(InvalidRate):
        FreshnessMonitor(rate, periods=periods)


def test_watchdog_names_the_stale_streams() -> None:
    clock = FakeClock()
    watchdog = FreshnessWatchdog(
        [StreamSpec("MTMR/measured_js", 1000.0), StreamSpec("PSM1/measured_js", 100.0)], clock=clock
    )
    assert watchdog.stale() == ("MTMR/measured_js", "PSM1/measured_js")
    watchdog.mark("MTMR/measured_js")
    watchdog.mark("PSM1/measured_js")
    assert watchdog.all_fresh()
    clock.t += 0.005  # 5 ms: stale at 1 kHz, fresh at 100 Hz (30 ms)
    assert watchdog.stale() == ("MTMR/measured_js",)
    watchdog.reset()
    assert len(watchdog.stale()) == 2


def test_next_stale_is_when_the_first_fresh_stream_turns_stale() -> None:
    clock = FakeClock()
    watchdog = FreshnessWatchdog(
        [StreamSpec("MTMR/measured_js", 1000.0), StreamSpec("PSM1/measured_cp", 100.0)], clock=clock
    )
    assert watchdog.next_stale_s() == -math.inf  # never arrived: stale already
    watchdog.mark("MTMR/measured_js", 100.0)
    watchdog.mark("PSM1/measured_cp", 100.001)
    assert watchdog.next_stale_s() == pytest.approx(100.003)  # the MTM state, 3 ms after its arrival
    assert not watchdog.stale(watchdog.next_stale_s() - 1e-9)
    assert watchdog.stale(watchdog.next_stale_s() + 1e-9) == ("MTMR/measured_js",)
    assert FreshnessWatchdog([]).next_stale_s() == math.inf
