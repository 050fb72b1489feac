"""Data freshness, not liveliness: is the newest sample of a stream younger than N periods?

Zenoh's liveliness tokens outlive a frozen process by the lease (about 10 s on this machine), far too
long for a 1 kHz loop, so the guidance judges its inputs by when their newest sample *arrived*, on the
local monotonic clock (message stamps come from another machine's wall clock and may jump). The
rule: MTM or PSM state older than three periods is stale. Pure: no bus, an injectable clock.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass

from app.bus.errors import InvalidRate

__all__ = ["DEFAULT_STALE_PERIODS", "FreshnessMonitor", "FreshnessWatchdog", "StreamSpec"]

DEFAULT_STALE_PERIODS = 3.0  # older than three periods is stale: the cue is zero within three missed periods


def _positive(what: str, value: float) -> float:
    if not (math.isfinite(value) and value > 0.0):
        raise InvalidRate(f"{what} must be a positive finite number, got {value!r}")
    return float(value)


class FreshnessMonitor:
    """One stream expected at ``rate_hz``; stale when its newest sample is older than ``periods`` periods.

    A stream that has never delivered a sample is stale. Thread-safe: ``mark`` is called from zenoh's
    callback thread, ``is_stale`` from the control loop.
    """

    def __init__(
        self,
        rate_hz: float,
        *,
        periods: float = DEFAULT_STALE_PERIODS,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.rate_hz = _positive("rate_hz", rate_hz)
        self.periods = _positive("periods", periods)
        self.max_age_s = self.periods / self.rate_hz  # [s]
        self._clock = clock
        self._lock = threading.Lock()
        self._last_s: float | None = None

    def mark(self, now_s: float | None = None) -> None:
        """A sample arrived (at ``now_s`` on the monitor's clock; now if omitted)."""
        t = self._clock() if now_s is None else now_s
        with self._lock:
            if self._last_s is None or t > self._last_s:
                self._last_s = t

    def age_s(self, now_s: float | None = None) -> float:
        """Age [s] of the newest sample; +inf if none arrived yet."""
        with self._lock:
            last = self._last_s
        if last is None:
            return math.inf
        return (self._clock() if now_s is None else now_s) - last

    def is_stale(self, now_s: float | None = None) -> bool:
        return self.age_s(now_s) > self.max_age_s

    def stale_at_s(self) -> float:
        """When the stream turns stale if nothing more arrives (monitor clock [s]); -inf if it never arrived."""
        with self._lock:
            last = self._last_s
        return -math.inf if last is None else last + self.max_age_s

    def reset(self) -> None:
        """Forget every sample (e.g. after a fault, so only data newer than the re-enable counts)."""
        with self._lock:
            self._last_s = None


@dataclass(frozen=True, slots=True)
class StreamSpec:
    """A watched stream: a readable name (often the key) and its expected rate [Hz]."""

    name: str
    rate_hz: float
    periods: float = DEFAULT_STALE_PERIODS


class FreshnessWatchdog:
    """Several streams at once, e.g. MTM and PSM state for the guidance loop: which are stale?"""

    def __init__(self, streams: Iterable[StreamSpec], *, clock: Callable[[], float] = time.monotonic) -> None:
        self._monitors = {s.name: FreshnessMonitor(s.rate_hz, periods=s.periods, clock=clock) for s in streams}
        self._clock = clock

    def monitor(self, name: str) -> FreshnessMonitor:
        return self._monitors[name]

    def mark(self, name: str, now_s: float | None = None) -> None:
        self._monitors[name].mark(now_s)

    def stale(self, now_s: float | None = None) -> tuple[str, ...]:
        """Names of the stale streams, in declaration order; empty when every stream is fresh."""
        t = self._clock() if now_s is None else now_s
        return tuple(name for name, monitor in self._monitors.items() if monitor.is_stale(t))

    def next_stale_s(self) -> float:
        """The earliest time at which a stream turns stale if nothing more arrives (monitor clock [s]).

        A loop that sleeps until then checks staleness the moment it happens instead of a period later.
        -inf when a stream never arrived (stale already), +inf with no streams."""
        return min((m.stale_at_s() for m in self._monitors.values()), default=math.inf)

    def all_fresh(self, now_s: float | None = None) -> bool:
        return not self.stale(now_s)

    def reset(self) -> None:
        for monitor in self._monitors.values():
            monitor.reset()
