"""The guidance's state machine on a simulated clock: start-up, the two-level watchdog, latches, re-enable,
and the cue's ramped return after a dropout (with the real law)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from app.bus.schemas import FaultKindName
from app.control import CartesianImpedance, GuidanceMode
from app.control.guidance_cue import GuidanceCue
from app.control.guidance_machine import (
    DVRK_HARDWARE_WATCHDOG_S,
    Enable,
    EnableOutcome,
    FaultKind,
    GuidanceMachine,
    InputFault,
    Observation,
    Phase,
    ResetCoupling,
    WatchedStream,
)
from app.control.step_response import NOMINAL_Q_MTM_DEG
from app.kinematics.se3 import make_transform
from app.models import build_mtm_model, load_mtm
from app.sim.episode import EPISODE_GAINS, EPISODE_SAFETY

PERIOD_S = 1e-3  # the loop and the MTM state at 1 kHz
STALE_S = 3 * PERIOD_S  # three periods
LINK_LIMIT_S = 0.05


def _machine() -> GuidanceMachine:
    streams = [
        WatchedStream("MTM state", "MTMR/measured_js", STALE_S),
        WatchedStream("PSM state", "PSM1/measured_cp", STALE_S),
    ]
    return GuidanceMachine(streams, max_link_delay_s=LINK_LIMIT_S)


def _seen(age_s: float, **changes: object) -> Observation:
    return Observation((age_s, 0.0), **changes)  # type: ignore[arg-type]


def test_the_wire_names_the_same_fault_kinds() -> None:
    assert set(FaultKindName.__args__) == {k.value for k in FaultKind}  # type: ignore[attr-defined]
    latched = {k for k in FaultKind if k.latched}
    assert latched == {"watchdog", "link_delay", "nan_input", "driver_lost", "optimiser_gone"}


def test_until_the_first_mtm_sample_it_waits_and_latches_nothing() -> None:
    m = _machine()
    for _ in range(50):  # long past 30 ms of "gap": nothing ever arrived, so nothing latches
        d = m.decide(Observation((math.inf, 0.0)))
        assert d.phase is Phase.WAITING and d.fault_kind is FaultKind.WAITING and not d.hold
    assert d.fault == "waiting for MTM state"
    m.command(InputFault(FaultKind.OPTIMISER_GONE, "gone"), (math.inf, 0.0))  # before start-up: not latched
    assert m.decide(_seen(0.0)).phase is Phase.ENGAGED
    assert m.latched_faults == 0 and m.dropouts == 0


def test_a_short_gap_is_a_dropout_zero_at_once_no_latch_and_the_cue_resumes_by_itself() -> None:
    m = _machine()
    assert m.decide(_seen(0.0)).phase is Phase.ENGAGED
    # The last sample arrived at t = 0; periods run every millisecond (and the timer the moment it turns stale).
    phases = [m.decide(_seen(age)).phase for age in (1e-3, 2e-3, 3e-3, 3e-3 + 1e-5)]
    assert phases == [Phase.ENGAGED, Phase.ENGAGED, Phase.ENGAGED, Phase.DROPOUT]  # zero cue within 3 periods
    for k in range(4, 30):  # a 29 ms gap: still a dropout, never latched
        d = m.decide(_seen(k * PERIOD_S))
        assert d.phase is Phase.DROPOUT and d.fault_kind is FaultKind.DROPOUT and not d.hold
    assert d.phase.sends and d.fault is not None and "MTMR/measured_js" in d.fault
    assert m.decide(_seen(0.0)).phase is Phase.ENGAGED  # fresh again: no enable needed
    assert m.dropouts == 1 and m.latched_faults == 0 and m.latched is None


def test_a_gap_over_30_ms_latches_holds_once_and_only_an_enable_with_fresh_data_clears_it() -> None:
    m = _machine()
    m.decide(_seen(0.0))
    assert m.decide(_seen(0.010)).phase is Phase.DROPOUT
    d = m.decide(_seen(DVRK_HARDWARE_WATCHDOG_S + 1e-4))
    assert d.phase is Phase.LATCHED and d.fault_kind is FaultKind.WATCHDOG and d.hold
    assert not d.phase.sends
    again = m.decide(_seen(0.0))  # fresh data alone does not resume, and the hold went once
    assert again.phase is Phase.LATCHED and again.fault_kind is FaultKind.WATCHDOG and not again.hold
    assert m.command(Enable(True), (0.05, 0.0)) is EnableOutcome.REFUSED and m.enables_refused == 1
    assert m.decide(_seen(0.0)).phase is Phase.LATCHED
    assert m.command(Enable(True), (0.0, 0.0)) is EnableOutcome.CLEARED
    assert m.couple_again and m.decide(_seen(0.0)).phase is Phase.ENGAGED
    assert m.latched_faults == 1 and m.dropouts == 1


def test_a_stream_whose_stale_limit_exceeds_the_hardware_watchdog_latches_at_once() -> None:
    """A 100 Hz ROS stream is stale after 30 ms: every gap beyond it latches, there is no dropout window."""
    m = GuidanceMachine([WatchedStream("MTM state", "MTMR/measured_js", 0.030)], max_link_delay_s=LINK_LIMIT_S)
    m.decide(Observation((0.0,)))
    assert m.decide(Observation((0.0301,))).fault_kind is FaultKind.WATCHDOG


def test_a_stream_may_have_a_longer_dropout_window_of_its_own() -> None:
    """The PSM's 100 Hz pose enters the cue only at coupling: its gaps latch beyond 100 ms, not 30 ms."""
    m = GuidanceMachine(
        [WatchedStream("MTM state", "MTMR/measured_js", STALE_S),
         WatchedStream("PSM state", "PSM1/measured_cp", 0.030, latch_after_s=0.100)],
        max_link_delay_s=LINK_LIMIT_S,
    )  # fmt: skip
    m.decide(Observation((0.0, 0.0)))
    assert m.decide(Observation((0.0, 0.060))).fault_kind is FaultKind.DROPOUT
    assert m.decide(Observation((0.0, 0.101))).fault_kind is FaultKind.WATCHDOG


@pytest.mark.parametrize("kind", [FaultKind.NAN_INPUT, FaultKind.DRIVER_LOST, FaultKind.OPTIMISER_GONE])
def test_reported_input_faults_latch_at_the_next_period(kind: FaultKind) -> None:
    m = _machine()
    m.decide(_seen(0.0))
    m.command(InputFault(kind, f"test: {kind}"), (0.0, 0.0))
    d = m.decide(_seen(0.0))
    assert (d.phase, d.fault_kind, d.fault, d.hold) == (Phase.LATCHED, kind, f"test: {kind}", True)
    assert m.command(Enable(True), (0.0, 0.0)) is EnableOutcome.CLEARED
    assert m.decide(_seen(0.0)).phase is Phase.ENGAGED


def test_a_reported_fault_latches_during_a_dropout_as_its_own_kind() -> None:
    """A NaN MTM stream is refused sample by sample, so it is also a gap: it must latch as nan_input."""
    m = _machine()
    m.decide(_seen(0.0))
    assert m.decide(_seen(0.010)).phase is Phase.DROPOUT
    m.command(InputFault(FaultKind.NAN_INPUT, "test: NaN"), (0.010, 0.0))
    assert m.decide(_seen(0.011)).fault_kind is FaultKind.NAN_INPUT


def test_link_delay_latches_readiness_off_and_targets_do_not() -> None:
    m = _machine()
    m.decide(_seen(0.0))
    assert m.decide(_seen(0.0, not_ready="PSM not ready (DISABLED, homed=True)")).fault_kind is FaultKind.NOT_READY
    assert m.decide(_seen(0.0, target_reason="no feasible grasp")).fault == "no target: no feasible grasp"
    assert m.command(Enable(False), (0.0, 0.0)) is EnableOutcome.OFF
    assert m.decide(_seen(0.0)).phase is Phase.OFF
    assert m.command(Enable(True), (0.0, 0.0)) is EnableOutcome.ON
    m.command(ResetCoupling(), (0.0, 0.0))
    assert m.couple_again and m.latched_faults == 0
    d = m.decide(_seen(0.0, link_delay_s=0.08))
    assert d.fault_kind is FaultKind.LINK_DELAY and d.hold and d.fault is not None and "80 ms" in d.fault


def test_after_a_dropout_the_cue_returns_ramped_at_the_force_rate_limit() -> None:
    q = np.radians(np.array(NOMINAL_Q_MTM_DEG))
    law = CartesianImpedance(build_mtm_model(load_mtm()), gains=EPISODE_GAINS, q_rest_mtm=q)
    cue = GuidanceCue(law, mode=GuidanceMode.JOINT_EFFORTS, limits=EPISODE_SAFETY, dt_s=PERIOD_S, scale=0.2)
    T_psm = make_transform(np.eye(3), [0.01, -0.02, -0.12])
    cue.couple(q, T_psm)
    target = T_psm.copy()
    target[:3, 3] += [0.01, 0.0, 0.0]  # 50 mm at the MTM: beyond the cap
    qd = np.zeros(7)
    step_N = EPISODE_SAFETY.force_rate_N_per_s * PERIOD_S

    def force(k: int) -> float:
        t = k * PERIOD_S
        out = cue.cue(target, q, qd, state_arrival_s=t, now_s=t)
        return float(np.linalg.norm(out.wrench_world[:3]))

    before = [force(k) for k in range(60)]
    assert before[-1] == pytest.approx(EPISODE_SAFETY.force_cap_N)
    zero = cue.zero(q, qd)  # the dropout's periods
    assert np.all(zero.wrench_world == 0.0) and zero.efforts is not None
    after = [force(k) for k in range(100, 140)]
    assert after[0] <= step_N + 1e-9
    assert all(b - a <= step_N + 1e-9 for a, b in itertools.pairwise(after))
    assert after[-1] == pytest.approx(EPISODE_SAFETY.force_cap_N)
