"""The guidance's state machine, bus-free: which phase a period is in, why, and what it must send.

One :meth:`GuidanceMachine.decide` per period, from what the period observed (:class:`Observation`: the age
of each watched stream's newest sample on the local monotonic clock, the arms' readiness, the MTM state's
link delay by its stamp, whether there is a target). Commands (:data:`MachineCommand`) and faults reported
by input callbacks reach it between periods, from the loop's own thread. Pure: no bus, no clock of its own.

Two levels of watchdog (the hazard reasoning is in docs/guidance.md):

- a *dropout*: a watched stream older than its stale limit (three of its periods) but not older than
  :data:`DVRK_HARDWARE_WATCHDOG_S`. The cue is exactly zero from the period that sees it, the master is
  still commanded (compensation only, so the arm's own watchdog does not trip), nothing latches, and the
  cue returns by itself, ramped in from zero at the force rate limit, once every stream is fresh again;
- a *latched fault* (:attr:`FaultKind.latched`): a gap over :data:`DVRK_HARDWARE_WATCHDOG_S`, the driver's
  liveliness lost, a link delay beyond the limit, a non-finite input, or the optimiser gone. The master is
  told to hold once (:attr:`Decision.hold`), nothing more is sent, and only an explicit enable received
  while every stream is fresh clears it.

Until every watched stream has delivered a first sample the machine is *waiting* and latches nothing.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum

__all__ = [
    "DVRK_HARDWARE_WATCHDOG_S",
    "Decision",
    "Enable",
    "EnableOutcome",
    "FaultKind",
    "GuidanceMachine",
    "InputFault",
    "MachineCommand",
    "Observation",
    "Phase",
    "ResetCoupling",
    "WatchedStream",
]

# [s] The dVRK's own watchdog: 30 ms without a command and the arm holds its position (docs/bus.md, "MTMR/hold";
# the simulated MTM, app.sim.mtm_plant, does the same). A gap in the MTM state shorter than that is one the arm
# itself rides out; a longer one it would not.
DVRK_HARDWARE_WATCHDOG_S = 0.030


class FaultKind(StrEnum):
    """Why the cue is not live. The first five never latch; the rest need an explicit enable."""

    WAITING = "waiting"  # a watched stream never delivered a sample (start-up)
    NOT_READY = "not_ready"  # an arm is not ENABLED and homed
    OFF = "off"  # the operator switched guidance off
    NO_TARGET = "no_target"  # no feasible optimum, or a stale one
    DROPOUT = "dropout"  # a short input gap: zero cue, back by itself
    WATCHDOG = "watchdog"  # an input gap longer than the dVRK's hardware watchdog
    LINK_DELAY = "link_delay"  # the MTM state older by its stamp than the link limit
    NAN_INPUT = "nan_input"  # a non-finite MTM state (refused by the decoder or the law)
    DRIVER_LOST = "driver_lost"  # the robot driver's liveliness token vanished
    OPTIMISER_GONE = "optimiser_gone"  # the optimiser's liveliness token vanished

    @property
    def latched(self) -> bool:
        return self in _LATCHED


_LATCHED = frozenset(
    {FaultKind.WATCHDOG, FaultKind.LINK_DELAY, FaultKind.NAN_INPUT, FaultKind.DRIVER_LOST, FaultKind.OPTIMISER_GONE}
)


class Phase(StrEnum):
    """What a period does: ``WAITING``, ``NOT_READY`` and ``LATCHED`` send nothing; ``DROPOUT``, ``OFF`` and
    ``NO_TARGET`` send a zero cue (in effort mode the arm is still compensated); ``ENGAGED`` sends the cue."""

    WAITING = "waiting"
    NOT_READY = "not_ready"
    LATCHED = "latched"
    DROPOUT = "dropout"
    OFF = "off"
    NO_TARGET = "no_target"
    ENGAGED = "engaged"

    @property
    def sends(self) -> bool:
        return self not in (Phase.WAITING, Phase.NOT_READY, Phase.LATCHED)


@dataclass(frozen=True, slots=True)
class WatchedStream:
    """An input the guidance cannot run without: its readable label, key and stale limit [s]."""

    label: str  # e.g. "MTM state"
    key: str  # e.g. "MTMR/measured_js"
    stale_after_s: float  # older than this (three of its periods) is a gap
    latch_after_s: float | None = None  # a gap longer than this latches; None: the machine's latch gap


@dataclass(frozen=True, slots=True)
class Enable:
    """The operator's guidance on/off (``guidance_enable``)."""

    enabled: bool


@dataclass(frozen=True, slots=True)
class ResetCoupling:
    """Latch eq. (18) again at the next period (``reset``)."""


@dataclass(frozen=True, slots=True)
class InputFault:
    """A latching fault an input callback saw between periods (driver or optimiser gone, a NaN state)."""

    kind: FaultKind
    text: str


MachineCommand = Enable | ResetCoupling | InputFault


class EnableOutcome(StrEnum):
    OFF = "off"  # switched off
    ON = "on"  # switched on (nothing was latched)
    CLEARED = "cleared"  # a latched fault cleared: the master must be freed
    REFUSED = "refused"  # a latched fault with a stream still stale: the fault stays


@dataclass(frozen=True, slots=True)
class Observation:
    """What one period saw. ``ages_s`` follows the machine's streams (+inf: never arrived);
    ``link_delay_s`` is the MTM state's age by its stamp (None when there is none);
    ``target_reason`` is None when there is a target."""

    ages_s: tuple[float, ...]
    not_ready: str | None = None
    link_delay_s: float | None = None
    target_reason: str | None = None


@dataclass(frozen=True, slots=True)
class Decision:
    phase: Phase
    fault_kind: FaultKind | None = None
    fault: str | None = None
    hold: bool = False  # a fault latched this period: tell the master to hold, once


class GuidanceMachine:
    """Phases, latches and the counts of dropouts and latched faults (module docstring)."""

    def __init__(
        self,
        streams: Sequence[WatchedStream],
        *,
        max_link_delay_s: float,
        latch_gap_s: float = DVRK_HARDWARE_WATCHDOG_S,
    ) -> None:
        self.streams = tuple(streams)
        self.max_link_delay_s = max_link_delay_s
        # A stream whose own stale limit is longer than the hardware watchdog latches at its stale limit.
        self.latch_after_s = tuple(
            max(latch_gap_s if s.latch_after_s is None else s.latch_after_s, s.stale_after_s) for s in self.streams
        )
        self.armed = True  # the operator wants guidance; on at start
        self.started = False  # every stream has delivered a sample
        self.latched: tuple[FaultKind, str] | None = None
        self.in_dropout = False
        self.dropouts = 0
        self.latched_faults = 0
        self.enables_refused = 0
        self.couple_again = True  # eq. (18) must be latched (again) before the next cue
        self._pending: InputFault | None = None

    # ------------------------------------------------------------------ between periods
    def command(self, command: MachineCommand, ages_s: tuple[float, ...]) -> EnableOutcome | None:
        """Apply one command; an :class:`Enable` returns its outcome."""
        if isinstance(command, ResetCoupling):
            self.couple_again = True
            return None
        if isinstance(command, InputFault):
            if self.started and self.latched is None and self._pending is None:
                self._pending = command  # latched by the next decide, which also sends the hold
            return None
        return self._enable(command.enabled, ages_s)

    def _enable(self, enabled: bool, ages_s: tuple[float, ...]) -> EnableOutcome:
        if not enabled:
            self.armed, self.couple_again = False, True
            return EnableOutcome.OFF
        outcome = EnableOutcome.ON
        if self.latched is not None:
            if self._stale(ages_s):
                self.enables_refused += 1
                return EnableOutcome.REFUSED
            self.latched, outcome = None, EnableOutcome.CLEARED
        self.armed, self.couple_again, self._pending = True, True, None
        return outcome

    def stale_keys(self, ages_s: tuple[float, ...]) -> tuple[str, ...]:
        return tuple(s.key for s, age in zip(self.streams, ages_s, strict=True) if age > s.stale_after_s)

    def _stale(self, ages_s: tuple[float, ...]) -> bool:
        return bool(self.stale_keys(ages_s))

    # ------------------------------------------------------------------ one period
    def _latch(self, kind: FaultKind, text: str) -> Decision:
        self.latched = (kind, text)
        self.latched_faults += 1
        self.in_dropout, self.couple_again, self._pending = False, True, None
        return Decision(Phase.LATCHED, kind, text, hold=True)

    def _waiting(self, ages_s: tuple[float, ...]) -> Decision | None:
        """Waiting while a stream has never delivered a sample; None (and started for good) once all have."""
        if not self.started:
            never = [s.label for s, age in zip(self.streams, ages_s, strict=True) if math.isinf(age)]
            if never:
                return Decision(Phase.WAITING, FaultKind.WAITING, "waiting for " + " and ".join(never))
            self.started = True
        return None

    def _gap(self, ages_s: tuple[float, ...]) -> Decision | None:
        """A dropout, or a watchdog latch; None when every stream is fresh."""
        stale = [(s, age, limit) for s, age, limit in zip(self.streams, ages_s, self.latch_after_s, strict=True)
                 if age > s.stale_after_s]  # fmt: skip
        if not stale:
            self.in_dropout = False
            return None
        gaps = ", ".join(f"{s.key} {1e3 * age:.1f} ms" for s, age, _ in stale)
        if any(age > limit for _, age, limit in stale):
            limit_ms = 1e3 * max(limit for _, _, limit in stale)
            return self._latch(FaultKind.WATCHDOG, f"watchdog: input gap {gaps} (latches beyond {limit_ms:g} ms)")
        if not self.in_dropout:
            self.in_dropout = True
            self.dropouts += 1
        return Decision(Phase.DROPOUT, FaultKind.DROPOUT, f"input gap: {gaps}; the cue resumes when it ends")

    def decide(self, seen: Observation) -> Decision:
        """The period's phase; latches what must latch (:attr:`Decision.hold` then set once)."""
        if self.latched is not None:
            return Decision(Phase.LATCHED, *self.latched)
        waiting = self._waiting(seen.ages_s)
        if waiting is not None:
            return waiting
        if self._pending is not None:  # a reported fault latches whatever the gaps (a NaN stream is one too)
            return self._latch(self._pending.kind, self._pending.text)
        gap = self._gap(seen.ages_s)
        if gap is not None:
            return gap
        if seen.not_ready is not None:
            self.couple_again = True
            return Decision(Phase.NOT_READY, FaultKind.NOT_READY, seen.not_ready)
        delay_s = seen.link_delay_s
        if delay_s is not None and delay_s > self.max_link_delay_s:
            limit_ms = 1e3 * self.max_link_delay_s
            why = f"link delay: MTM state {1e3 * delay_s:.0f} ms old by its stamp (limit {limit_ms:g} ms)"
            return self._latch(FaultKind.LINK_DELAY, why)
        if not self.armed:
            return Decision(Phase.OFF, FaultKind.OFF, "guidance off (send guidance_enable to switch it on)")
        if seen.target_reason is not None:
            return Decision(Phase.NO_TARGET, FaultKind.NO_TARGET, f"no target: {seen.target_reason}")
        return Decision(Phase.ENGAGED)
