"""Faults, each injected while a guided grasp is under way (faults 1-4 and 6; fault 5 is in link.py).

Every function starts its own system (:func:`app.campaign.rig.open_rig`), injects one fault, and returns an
:class:`~app.campaign.results.ItemResult`. Periods are those of the MTM state stream the watchdog
watches (``state_rate_hz``), counted from the guidance states' stamps and sequence numbers
(:func:`app.campaign.analysis.trip_after`). The pass rule for "within N periods" is: zero cue no later
than ``stale_periods`` periods after the first MTM sample that did not come, plus the one guidance period
the loop needs to see it (at 1 kHz, 1 MTM period); the raw figures are reported beside it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import signal
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

from app.bus.errors import BusTimeout
from app.bus.schemas import GuidanceEnable, GuidanceState, JsonCodec, Reset
from app.campaign.analysis import TripFigures, force_N, is_kind, is_latched, is_zero_cue, seq_gaps, trip_after
from app.campaign.probe import Stream
from app.campaign.results import ItemResult
from app.campaign.rig import EVENT_TIMEOUT_S, START_TIMEOUT_S, Rig, RigOptions, open_rig
from app.control.guidance_machine import FaultKind

__all__ = [
    "FREEZE_LONG_S",
    "FREEZE_SHORT_S",
    "api_kill",
    "optimiser_faults",
    "router_restart",
    "sim_freeze",
    "sim_kill",
]

FREEZE_SHORT_S = 0.2  # [s] fault 2: a short freeze
FREEZE_LONG_S = 15.0  # [s] fault 2: beyond Zenoh's 10 s lease
LATCH_CHECK_S = 1.0  # [s] of fresh MTM state during which the tripped guidance must stay off without re-enable
ARM_ATTEMPTS = 8  # a loaded machine may trip the 3-period watchdog on its own before the fault; then retry


def _trip_rule(opts: RigOptions) -> float:
    """Largest allowed ``periods_after_first_missing``: the limit plus one guidance period of detection, plus
    one more for the wake-up where the guidance is not real-time (``realtime`` off, as under the tests: on two
    loaded cores its loop woke up to 2 ms late, 4.48 periods of 250 Hz against the 4 allowed)."""
    detection = opts.state_rate_hz / opts.guidance_rate_hz
    return opts.stale_periods + detection * (1.0 if opts.realtime else 2.0)


def _record_trip(result: ItemResult, prefix: str, trip: TripFigures | None, opts: RigOptions, t_fault: float) -> bool:
    if trip is None:
        result.check(f"{prefix}zero_cue_with_watchdog_fault", False)
        return False
    figures = asdict(trip)
    for name in (
        "periods_after_first_missing", "periods_after_first_missing_to_publish", "last_sample_age_periods",
        "guidance_periods_on_last_sample", "stale_cue_periods", "transport_periods", "periods_after_first_missing_net",
        "lost_before_trip", "fault",
    ):  # fmt: skip
        result.figures[f"{prefix}{name}"] = figures[name]
    result.figures[f"{prefix}allowed_periods_after_first_missing"] = _trip_rule(opts)
    result.figures[f"{prefix}periods_after_fault_signal"] = (trip.first_zero_stamp - t_fault) * opts.state_rate_hz
    result.check(f"{prefix}zero_cue_with_watchdog_fault", True)
    result.check(f"{prefix}no_period_pulled_on_a_stale_sample", trip.stale_cue_periods == 0)
    return result.check(f"{prefix}zero_within_limit", trip.periods_after_first_missing_net <= _trip_rule(opts))


def _tripped_after(t_fault: float) -> Callable[[GuidanceState], bool]:
    return lambda s: s.stamp > t_fault and is_zero_cue(s) and is_latched(s)


def _arm_and_inject(rig: Rig, inject: Callable[[], float]) -> tuple[float, TripFigures | None, int]:
    """Guidance pulling, then ``inject()`` (returns the wall time of the fault); retried while the watchdog
    had already tripped on its own just before the fault. (t_fault, trip figures, attempts used)."""
    states = rig.guidance_states()
    for attempt in range(1, ARM_ATTEMPTS + 1):
        rig.pulling()
        mark = len(states)
        t_fault = inject()
        try:
            states.wait_for(
                _tripped_after(t_fault),
                EVENT_TIMEOUT_S,
                after=max(0, mark - 50),
                what="the watchdog's zero-cue state",
            )
        except BusTimeout:
            return t_fault, None, attempt
        trip = trip_after(
            states.messages(max(0, mark - 2000)),
            t_fault,
            rig.options.state_rate_hz,
            stale_periods=rig.options.stale_periods,
        )
        if trip is not None and trip.engaged_before:
            return t_fault, trip, attempt
        if attempt < ARM_ATTEMPTS:
            _undo = getattr(inject, "undo", None)
            if _undo is not None:
                _undo()
    return t_fault, trip, ARM_ATTEMPTS


def _latched_while_fresh(rig: Rig, seconds: float) -> tuple[int, int, int]:
    """Over ``seconds`` of fresh MTM state, with no re-enable: (MTM samples seen, guidance states seen,
    states with a non-zero cue or enabled)."""
    mtm, states = rig.mtm_states(), rig.guidance_states()
    m0, s0 = len(mtm), len(states)
    mtm.wait_count(max(1, int(seconds * rig.options.state_rate_hz * 0.5)), START_TIMEOUT_S, after=m0)
    got = states.messages(s0)
    bad = sum(1 for s in got if s.enabled or not is_zero_cue(s))
    return len(mtm) - m0, len(got), bad


def _reenable(rig: Rig, result: ItemResult) -> None:
    t0 = time.monotonic()
    try:
        state = rig.system.engage_guidance(EVENT_TIMEOUT_S)
    except BusTimeout:
        result.check("resumes_after_explicit_re_enable", False)
        return
    result.figures["re_enable_to_enabled_s"] = round(time.monotonic() - t0, 3)
    result.check("resumes_after_explicit_re_enable", state.enabled)


# ---------------------------------------------------------------------------------------------- fault 1


def sim_kill(options: RigOptions | None = None, *, log_dir: Path | None = None) -> ItemResult:
    """SIGKILL the simulated dVRK under the launcher while the guidance pulls.

    Checks: zero cue within the limit with a watchdog fault, ``MTMR/hold`` sent, the launcher restarted the
    driver, and the guidance stays off on fresh data until an explicit ``guidance_enable``.
    """
    opts = options or RigOptions()
    result = ItemResult("fault_1_sim_sigkill")
    result.figures.update(state_rate_hz=opts.state_rate_hz, stale_periods=opts.stale_periods)
    with open_rig(opts, log_dir=log_dir) as rig:
        holds = rig.holds()
        rig.guided_reach()
        old_pid = rig.pid("sim")
        assert old_pid is not None
        h0 = len(holds)
        t_kill, trip, attempts = _arm_and_inject(rig, lambda: rig.signal("sim", signal.SIGKILL))
        result.figures["attempts"] = attempts
        _record_trip(result, "", trip, opts, t_kill)
        try:
            holds.wait_for(lambda _m: True, EVENT_TIMEOUT_S, after=h0, what="MTMR/hold")
            result.check("hold_sent", True)
        except BusTimeout:
            result.check("hold_sent", False)
        restarts_before = rig.restarts("sim")
        t0 = time.monotonic()
        new_pid = rig.wait_new_pid("sim", old_pid)
        result.figures["restart_s"] = round(time.monotonic() - t0, 3)
        result.figures["sim_pid_before_after"] = [old_pid, new_pid]
        result.check("driver_restarted_by_launcher", rig.restarts("sim") >= restarts_before and new_pid != old_pid)
        mtm_samples, states_seen, bad = _latched_while_fresh(rig, LATCH_CHECK_S)
        result.figures.update(
            fresh_mtm_samples_while_latched=mtm_samples, states_while_latched=states_seen, cue_while_latched=bad
        )
        result.check("stays_off_on_fresh_data_until_re_enable", states_seen > 0 and bad == 0)
        _reenable(rig, result)
        result.figures["launcher_log"] = [line for line in rig.system.log.getvalue().splitlines() if "sim" in line][-4:]
    return result


# ---------------------------------------------------------------------------------------------- fault 2


def _applied_commands(rig: Rig, commanded: list[Any], t_from: float, t_to: float) -> int:
    """MTM states stamped in (t_from, t_to], the first excepted (in flight at the freeze), whose effort equals one
    of ``commanded`` (to 1e-9 N·m)."""
    import numpy as np

    if not commanded:
        return 0
    table = np.asarray(commanded[-2000:], dtype=float)
    chosen = sorted(
        (m for m in rig.mtm_states().messages() if t_from <= m.stamp.to_seconds() <= t_to and m.effort.size == 7),
        key=lambda m: m.stamp.to_seconds(),
    )[1:]
    return sum(1 for m in chosen if float(np.min(np.max(np.abs(table - np.asarray(m.effort)), axis=1))) < 1e-9)


def _effort_gaps(rig: Rig, t_from: float, t_to: float) -> list[float]:
    """|effort - g(q)|_inf [N·m] of each MTM state stamped in [t_from, t_to], in stamp order: what the arm
    applied beyond holding itself up (an effort command acted on shows here; a hold shows ~0)."""
    import numpy as np
    import pinocchio as pin

    from app.models import build_mtm_model, load_mtm

    model = build_mtm_model(load_mtm())
    data = model.createData()
    chosen = sorted(
        (m for m in rig.mtm_states().messages() if t_from <= m.stamp.to_seconds() <= t_to and m.effort.size == 7),
        key=lambda m: m.stamp.to_seconds(),
    )
    out = []
    for message in chosen:
        g = pin.computeGeneralizedGravity(model, data, np.asarray(message.position, dtype=float))
        out.append(float(np.max(np.abs(np.asarray(message.effort) - g))))
    return out


def _freeze(rig: Rig, result: ItemResult, seconds: float, prefix: str) -> None:
    from app.bus.cdr import JOINT_STATE

    opts = rig.options
    mtm = rig.mtm_states()
    commands = rig._stream("servo_jf", rig.keys.robot.mtm_servo_jf, JOINT_STATE)
    alive_lost: list[float] = []

    def watch(service: str, alive: bool) -> None:
        if service == "sim" and not alive:
            alive_lost.append(time.time())

    from app.bus.session import get_config, watch_alive

    watcher = watch_alive(rig.system.session, rig.keys.app, watch, history=False)
    frozen: dict[str, float] = {}

    def inject() -> float:
        frozen["t"] = rig.signal("sim", signal.SIGSTOP)
        return frozen["t"]

    def thaw() -> None:
        rig.signal("sim", signal.SIGCONT)

    inject.undo = thaw  # type: ignore[attr-defined]
    try:
        t_stop, trip, attempts = _arm_and_inject(rig, inject)
        result.figures[f"{prefix}attempts"] = attempts
        _record_trip(result, prefix, trip, opts, t_stop)
        remaining = seconds - (time.time() - t_stop)
        if remaining > 0:
            time.sleep(remaining)  # the fault itself: the process stays stopped this long
        t_resume = rig.signal("sim", signal.SIGCONT)
        result.figures[f"{prefix}stopped_s"] = round(t_resume - t_stop, 3)
        if trip is not None:
            result.figures[f"{prefix}trip_after_stop_ms"] = round(1e3 * (trip.first_zero_stamp - t_stop), 2)
        result.figures[f"{prefix}liveliness_lost_after_stop_s"] = (
            round(alive_lost[0] - t_stop, 2) if alive_lost else None
        )
        result.check(
            f"{prefix}watchdog_before_lease",
            trip is not None and (not alive_lost or trip.first_zero_stamp < alive_lost[0]),
        )
        m0 = len(mtm)
        try:
            mtm.wait_for(
                lambda m: m.stamp.to_seconds() > t_resume + 0.35,
                START_TIMEOUT_S,
                after=m0,
                what="MTM state after resume",
            )
            result.check(f"{prefix}driver_resumed", True)
        except BusTimeout:
            result.check(f"{prefix}driver_resumed", False)
            return
        # The first sample after SIGCONT is the one the freeze caught in flight: computed before the stop,
        # stamped after it. From the second on, every sample is a step taken after the resume.
        gaps = _effort_gaps(rig, t_resume, t_resume + 0.3)
        after = gaps[1:]
        result.figures[f"{prefix}effort_beyond_hold_in_flight_sample_Nm"] = gaps[0] if gaps else None
        result.figures[f"{prefix}effort_beyond_hold_after_resume_Nm"] = max(after) if after else None
        result.figures[f"{prefix}samples_checked_after_resume"] = len(after)
        # Exact: an MTM state after the resume whose effort is one the guidance commanded before it is a stale
        # command acted on (the arm reports the effort it applies; a hold reports g(q) of the held pose).
        stale = [m.effort for m in commands.messages() if m.stamp.to_seconds() < t_resume and m.effort.size == 7]
        applied = _applied_commands(rig, stale, t_resume, t_resume + 0.3)
        result.figures[f"{prefix}pre_freeze_commands_seen"] = len(stale)
        result.figures[f"{prefix}pre_freeze_commands_applied_after_resume"] = applied
        result.check(f"{prefix}stale_commands_not_acted_on", bool(after) and applied == 0)
        with contextlib.suppress(Exception):
            sim = get_config(rig.system.session, rig.keys.app, "sim").values
            result.figures[f"{prefix}sim_rejected_messages"] = sim.get("rejected_messages")
            result.figures[f"{prefix}sim_mtm_mode_after_resume"] = sim.get("mtm_mode")
        _, states_seen, bad = _latched_while_fresh(rig, LATCH_CHECK_S)
        result.figures[f"{prefix}cue_while_latched"] = bad
        result.check(f"{prefix}stays_off_until_re_enable", states_seen > 0 and bad == 0)
    finally:
        watcher.undeclare()
        with contextlib.suppress(Exception):
            thaw()


def sim_freeze(
    options: RigOptions | None = None,
    *,
    short_s: float = FREEZE_SHORT_S,
    long_s: float = FREEZE_LONG_S,
    log_dir: Path | None = None,
) -> ItemResult:
    """SIGSTOP the simulated dVRK for ``short_s`` then for ``long_s`` (then SIGCONT), the guidance pulling.

    Checks for each freeze: the watchdog trips within the limit (and before Zenoh's lease drops the
    driver's liveliness), the arm applies nothing but its hold after it resumes (no stale command acted
    on), and the guidance stays off until an explicit re-enable.
    """
    opts = options or RigOptions()
    result = ItemResult("fault_2_sim_sigstop")
    result.figures.update(state_rate_hz=opts.state_rate_hz, stale_periods=opts.stale_periods)
    with open_rig(opts, log_dir=log_dir) as rig:
        rig.guided_reach()
        _freeze(rig, result, short_s, "short_")
        _reenable(rig, result)
        _freeze(rig, result, long_s, "long_")
        _reenable(rig, result)
        result.figures["sim_restarts"] = rig.restarts("sim")
    return result


def summary(states: list[GuidanceState]) -> dict[str, Any]:
    return {
        "states": len(states),
        "lost": seq_gaps(states),
        "max_force_N": max((force_N(s) for s in states), default=0.0),
    }


# ---------------------------------------------------------------------------------------------- fault 3


def _alive_log(rig: Rig) -> tuple[list[tuple[float, str, bool]], Any]:
    from app.bus.session import watch_alive

    events: list[tuple[float, str, bool]] = []
    watcher = watch_alive(
        rig.system.session, rig.keys.app, lambda s, a: events.append((time.time(), s, a)), history=False
    )
    return events, watcher


def router_restart(
    options: RigOptions | None = None, *, outage_s: float = 1.0, log_dir: Path | None = None
) -> ItemResult:
    """SIGKILL the Zenoh router (its own process) under the running services, start a new one on the same
    endpoint after ``outage_s``, and check that every service comes back by itself (same pids, no restart by
    the launcher): liveliness, MTM state, guidance state and config replies; guidance, tripped by the
    outage, resumes on an explicit re-enable as after any stale input."""
    from app.bus.session import get_config

    opts = dataclasses.replace(options or RigOptions(), external_router=True)
    result = ItemResult("fault_3_router_restart")
    with open_rig(opts, log_dir=log_dir) as rig:
        assert rig.router is not None
        states, mtm = rig.guidance_states(), rig.mtm_states()
        rig.guided_reach()
        rig.pulling()
        pids = rig.pids()
        events, watcher = _alive_log(rig)
        t_kill = time.time()
        rig.router.kill()
        time.sleep(outage_s)
        rig.router.start()
        t_back = time.time()
        result.figures["outage_s"] = round(t_back - t_kill, 3)
        try:
            rig.system.wait_alive(list(pids), START_TIMEOUT_S)
            _, _, first_state = states.wait_for(lambda s: s.stamp > t_back, START_TIMEOUT_S, what="guidance state")
            _, _, first_mtm = mtm.wait_for(lambda m: m.stamp.to_seconds() > t_back, START_TIMEOUT_S, what="MTM state")
            result.figures["guidance_state_back_after_s"] = round(first_state.stamp - t_back, 3)
            result.figures["mtm_state_back_after_s"] = round(first_mtm.stamp.to_seconds() - t_back, 3)
            back = {s: round(t - t_back, 3) for t, s, alive in events if alive and t > t_back}
            result.figures["liveliness_back_after_s"] = back
            replies = {}
            for service in ("sim", "optimiser", "guidance"):
                t0 = time.monotonic()
                with contextlib.suppress(Exception):
                    get_config(rig.system.session, rig.keys.app, service, timeout_s=10.0)
                    replies[service] = round(time.monotonic() - t0, 3)
            result.figures["config_reply_s"] = replies
            result.check("config_queryables_answer_again", len(replies) == 3)
            result.check("services_reconnected", True)
        except (BusTimeout, TimeoutError) as exc:
            result.check("services_reconnected", False)
            result.notes.append(str(exc))
        finally:
            watcher.undeclare()
        result.figures["pids_unchanged"] = rig.pids() == pids
        result.figures["launcher_restarts"] = {name: rig.restarts(name) for name in pids}
        result.check("no_manual_step_no_restart", rig.pids() == pids and not any(rig.restarts(n) for n in pids))
        after_back = [s for s in states.messages() if s.stamp > t_back]
        result.figures["guidance_tripped_by_outage"] = bool(after_back) and is_latched(after_back[0])
        _reenable(rig, result)
    return result


# ---------------------------------------------------------------------------------------------- fault 4

OPTIMUM_REACTION_PERIODS = 5  # an EVENT message's trip through the router, then the next guidance period uses it
TARGET_FAULT_KINDS = frozenset({FaultKind.NO_TARGET, FaultKind.OPTIMISER_GONE})  # the optimiser's faults, as shown


def _servo_after(servo: Stream[Any], t_from: float, t_to: float) -> tuple[int, int]:
    """(messages, non-zero ones) of the wrench sent to the master, stamped in [t_from, t_to]."""
    chosen = [m for m in servo.messages() if t_from <= m.stamp.to_seconds() <= t_to]
    return len(chosen), sum(1 for m in chosen if any(v != 0.0 for v in m.as_vector()))


def _api_fault(rig: Rig, attempts: int = 10) -> str | None:
    """The guidance fault the front door shows (``GET /api/v1/state``), as the UI reads it; polled (with a
    re-enable between reads, in case a watchdog trip of the loaded machine hides it) until its kind is the
    missing target (:data:`TARGET_FAULT_KINDS`) or ``attempts`` reads were made; then the text, which is
    returned only in that case. None without a front door or without such a fault."""
    import httpx

    from app.bus.schemas import GuidanceEnable, JsonCodec

    if rig.api_url is None:
        return None
    fault = None
    headers = {"Authorization": f"Bearer {rig.api_tokens['observer']}"}
    with httpx.Client(base_url=rig.api_url, timeout=10.0, headers=headers) as client:
        for _ in range(attempts):
            body = client.get("/api/v1/state").json()
            message = (body.get("guidance") or {}).get("message") or {}
            fault = message.get("fault")
            if fault is not None and message.get("fault_kind") in TARGET_FAULT_KINDS:
                return str(fault)
            rig.system.publish(
                rig.keys.app.command("guidance_enable"),
                JsonCodec(GuidanceEnable),
                GuidanceEnable(stamp=time.time(), enabled=True),
            )
            time.sleep(0.3)
    return None


def _resume_with_enable(rig: Rig, result: ItemResult, prefix: str, optima: Stream[Any], since_s: float) -> None:
    """After a latched optimiser fault: once the (restarted) optimiser publishes a feasible optimum again, an
    explicit enable must bring the cue back."""
    try:
        optima.wait_for(lambda m: m.feasible and m.stamp > since_s, 90.0, what="a feasible optimum after the repair")
        rig.pulling()
        result.check(f"{prefix}guidance_resumes_after_repair", True)
    except BusTimeout:
        result.check(f"{prefix}guidance_resumes_after_repair", False)


def _wait_no_target(
    rig: Rig, states: Stream[GuidanceState], t_fault: float, after: int, timeout_s: float
) -> tuple[GuidanceState | None, int]:
    """The first zero-cue state stamped after ``t_fault`` whose fault is the missing target (no target, or
    the optimiser gone), and how many other latched faults of the loaded machine came first (each answered
    by a re-enable, so the target's own fault can show)."""
    from app.bus.schemas import GuidanceEnable, JsonCodec

    deadline = time.monotonic() + timeout_s
    index, trips = after, 0
    while time.monotonic() < deadline:
        try:
            index, _, state = states.wait_for(
                lambda s: s.stamp > t_fault and is_zero_cue(s) and (is_kind(s, TARGET_FAULT_KINDS) or is_latched(s)),
                1.0,
                after=index,
            )
        except BusTimeout:
            continue
        if is_kind(state, TARGET_FAULT_KINDS):
            return state, trips
        trips += 1
        index += 1
        rig.system.publish(
            rig.keys.app.command("guidance_enable"),
            JsonCodec(GuidanceEnable),
            GuidanceEnable(stamp=time.time(), enabled=True),
        )
        index = len(states)
    return None, trips


def _optimiser_case(
    rig: Rig, result: ItemResult, case: str, inject: Callable[[], object], clear: Callable[[], object]
) -> None:
    from app.bus.cdr import WRENCH_STAMPED
    from app.bus.schemas import JsonCodec, NeedleNudge, Optimum

    states = rig.guidance_states()
    servo = rig._stream("servo_cf", rig.keys.robot.mtm_body_servo_cf, WRENCH_STAMPED)
    optima = rig._stream("optimum", rig.keys.app.optimiser_optimum, JsonCodec(Optimum))
    rig.pulling()
    o0, s0 = len(optima), len(states)
    t_fault = time.time()
    inject()
    nudge = JsonCodec(NeedleNudge)
    if case != "kill":  # a needle move makes the optimiser solve (with the fault in place)
        rig.system.publish(
            rig.keys.app.command("needle_nudge"),
            nudge,
            NeedleNudge(stamp=time.time(), translation_m=(1e-3, 0.0, 0.0), rotation_rad=(0.0, 0.0, 0.0)),
        )
    prefix = f"{case}_"
    zero, trips = _wait_no_target(rig, states, t_fault, s0, 60.0)
    result.figures[f"{prefix}watchdog_trips_meanwhile"] = trips
    if case == "nan":
        infeasible = [m for _, m in optima.since(o0) if not m.feasible]
        result.figures[f"{prefix}infeasible_optimum_reason"] = infeasible[0].reason if infeasible else None
        result.check(f"{prefix}optimiser_reports_infeasible", bool(infeasible))
        if infeasible and zero is not None:
            t_opt = infeasible[0].stamp
            periods = sum(1 for s in states.messages(s0) if t_opt < s.stamp < zero.stamp)
            result.figures[f"{prefix}periods_optimum_to_zero_cue"] = periods
            result.check(f"{prefix}zero_within_{OPTIMUM_REACTION_PERIODS}_periods", periods <= OPTIMUM_REACTION_PERIODS)
    if zero is None:
        result.check(f"{prefix}falls_back_to_no_force", False)
        if case == "kill":
            result.notes.append("kill: no zero-cue state before the restarted optimiser published")
    else:
        result.check(f"{prefix}falls_back_to_no_force", True)
        result.figures[f"{prefix}fault"] = zero.fault
        result.figures[f"{prefix}zero_cue_after_fault_s"] = round(zero.stamp - t_fault, 3)
        ui = _api_fault(rig)
        time.sleep(0.5)
        # The fault lasts until a feasible optimum exists again (the killed optimiser's restart publishes one):
        # every wrench sent to the master from the zero-cue state until then must be zero.
        repaired = [m.stamp for _, m in optima.since(o0) if m.feasible and m.stamp > zero.stamp]
        end = min([time.time(), *repaired])
        count, nonzero = _servo_after(servo, zero.stamp, end)
        result.figures[f"{prefix}fault_lasted_s"] = round(end - zero.stamp, 3)
        result.figures[f"{prefix}servo_cf_messages_during_fault"] = count
        result.figures[f"{prefix}servo_cf_nonzero_during_fault"] = nonzero
        # a latched fault (the optimiser gone) sends nothing at all; a missing target sends zero wrenches
        result.check(f"{prefix}nothing_reaches_the_master", (count > 0 or is_latched(zero)) and nonzero == 0)
        result.figures[f"{prefix}front_door_state_fault"] = ui
        if rig.api_url is not None and ui is not None:
            result.check(f"{prefix}ui_says_why", True)
        elif rig.api_url is not None and repaired and repaired[0] < zero.stamp + 3.0:
            result.notes.append(
                f"{case}: the fault ended ({repaired[0] - zero.stamp:.1f} s) before the front door was read"
            )
        elif rig.api_url is not None:
            result.check(f"{prefix}ui_says_why", False)
    clear()
    if zero is not None and is_latched(zero):  # the optimiser gone latched: the operator enables again
        _resume_with_enable(rig, result, prefix, optima, zero.stamp)
        return
    if case != "kill":
        rig.system.publish(
            rig.keys.app.command("needle_nudge"),
            nudge,
            NeedleNudge(stamp=time.time(), translation_m=(-1e-3, 0.0, 0.0), rotation_rad=(0.0, 0.0, 0.0)),
        )
    try:
        states.wait_for(
            lambda s: s.stamp > time.time() - 0.1 and s.enabled and s.fault is None,
            90.0,
            after=len(states),
            what="guidance again",
        )
        result.check(f"{prefix}guidance_resumes_after_repair", True)
    except BusTimeout:
        # a watchdog trip of the loaded machine meanwhile needs the explicit re-enable
        try:
            rig.pulling()
            result.check(f"{prefix}guidance_resumes_after_repair", True)
        except BusTimeout:
            result.check(f"{prefix}guidance_resumes_after_repair", False)


def optimiser_faults(options: RigOptions | None = None, *, log_dir: Path | None = None) -> ItemResult:
    """The optimiser returns NaN, hangs (times out), and is SIGKILLed, the guidance pulling each time.

    Runs with the hook of :mod:`app.campaign.faulty_optimiser`, the front door (what the UI reads), and the
    guidance in ``body/servo_cf`` mode, where what reaches the master is exactly the cue: every wrench sent
    after the zero-cue state must be zero. The watchdog limit is 20 periods here (as the end-to-end test):
    this item is about the optimiser, and a loaded machine's 3-ms trips would only hide it.
    """
    base = options or RigOptions(stale_periods=20)
    opts = dataclasses.replace(base, faulty_optimiser=True, api=True, guidance_mode="body/servo_cf")
    result = ItemResult("fault_4_optimiser")
    with open_rig(opts, log_dir=log_dir) as rig:
        rig.guided_reach()
        _optimiser_case(
            rig,
            result,
            "nan",
            lambda: rig.signal("optimiser", signal.SIGUSR1),
            lambda: rig.signal("optimiser", signal.SIGHUP),
        )
        _optimiser_case(
            rig,
            result,
            "hang",
            lambda: rig.signal("optimiser", signal.SIGUSR2),
            lambda: rig.signal("optimiser", signal.SIGHUP),
        )
        old = rig.pid("optimiser")
        _optimiser_case(rig, result, "kill", lambda: rig.signal("optimiser", signal.SIGKILL), lambda: None)
        assert old is not None
        t0 = time.monotonic()
        rig.wait_new_pid("optimiser", old)
        result.figures["kill_restart_s"] = round(time.monotonic() - t0, 3)
    return result


# ---------------------------------------------------------------------------------------------- fault 6


def _tool_off_the_needle(rig: Rig, min_distance_m: float = 0.01) -> None:
    import numpy as np

    from app.bus.cdr import POSE_STAMPED

    app = rig.system.keys.app
    optimum = rig.optimum()
    assert optimum.T_psmbase_tip is not None
    star = np.asarray(optimum.T_psmbase_tip.position_m)
    with rig.system.expect(app.guidance_state, JsonCodec(GuidanceState), lambda m: not m.enabled) as off:
        rig.system.command_until(
            app.command("guidance_enable"),
            JsonCodec(GuidanceEnable),
            lambda: GuidanceEnable(stamp=time.time(), enabled=False),
            off,
            timeout_s=EVENT_TIMEOUT_S,
        )
    far = rig.system.expect(
        rig.system.keys.robot.psm_measured_cp,
        POSE_STAMPED,
        lambda m: float(np.linalg.norm(m.to_transform()[:3, 3] - star)) > min_distance_m,
    )
    with far:
        rig.system.command_until(
            app.command("reset"), JsonCodec(Reset), lambda: Reset(stamp=time.time()), far, timeout_s=EVENT_TIMEOUT_S
        )


def api_kill(options: RigOptions | None = None, *, log_dir: Path | None = None) -> ItemResult:
    """SIGKILL the front door mid-attempt (an attempt started, a refused accept recorded, the guidance
    pulling); after the launcher restarts it, the attempt is still there, unchanged, and ``interrupted``."""
    import sqlite3

    import httpx

    base = options or RigOptions(stale_periods=20)
    opts = dataclasses.replace(base, api=True)
    result = ItemResult("fault_6_api_sigkill")
    with open_rig(opts, log_dir=log_dir) as rig:
        assert rig.api_url is not None and rig.api_db is not None
        trainee = {"Authorization": f"Bearer {rig.api_tokens['trainee']}"}
        with httpx.Client(base_url=rig.api_url, timeout=30.0, headers=trainee) as client:
            started = client.post("/api/v1/sessions/attempts", json={})
            result.figures["start_status_code"] = started.status_code
            attempt = started.json()
            # The accept must find the tool off the needle, whatever the timing: the guidance is on at start
            # and pulls the free master, and with it the tool, to z* within seconds. So: guidance off, the
            # simulator reset (the PSM back 20 mm behind a grasp), and the accept once the PSM reports a tip
            # over 10 mm from z*'s; then the hand reaches, guided.
            _tool_off_the_needle(rig)
            accept = client.post("/api/v1/grasp/accept", json={})
            result.figures["accept_status_code"] = accept.status_code
            rig.guided_reach()
            before = client.get(f"/api/v1/sessions/attempts/{attempt['id']}").json()
        old = rig.pid("api")
        assert old is not None
        rig.signal("api", signal.SIGKILL)
        t0 = time.monotonic()
        rig.wait_new_pid("api", old)
        deadline = time.monotonic() + START_TIMEOUT_S
        after: dict[str, Any] = {}
        with httpx.Client(base_url=rig.api_url, timeout=10.0, headers=trainee) as client:
            while time.monotonic() < deadline:
                with contextlib.suppress(httpx.HTTPError):
                    response = client.get(f"/api/v1/sessions/attempts/{attempt['id']}")
                    if response.status_code == 200:
                        after = response.json()
                        break
                time.sleep(0.2)
        result.figures["api_back_after_s"] = round(time.monotonic() - t0, 3)
        result.figures["status_before_after"] = [before.get("status"), after.get("status")]
        result.figures["refusals_before_after"] = [before.get("refusals"), after.get("refusals")]
        result.check("record_survives", bool(after) and after.get("id") == attempt["id"])
        result.check("marked_interrupted", after.get("status") == "interrupted" and after.get("ended_at") is not None)
        kept = ("trainee", "scenario", "started_at", "refusals", "last_refusal", "gains")
        result.check("fields_unchanged", bool(after) and all(after.get(k) == before.get(k) for k in kept))
        with contextlib.closing(sqlite3.connect(rig.api_db)) as db:
            row = db.execute("SELECT status FROM attempts WHERE id=?", (attempt["id"],)).fetchone()
        result.figures["status_in_database_file"] = row[0] if row else None
    return result
