"""The guidance service: the 1 kHz loop that pulls the surgeon's hand to the optimal grasp (eqs. 18, 20-22).

Start with ``python -m app.services.guidance [--connect tcp/127.0.0.1:7447] [--mode servo_jf|body/servo_cf]``
(or ``needleguide service guidance``). The only publisher of commands to the master (``MTMR/servo_jf`` or
``MTMR/body/servo_cf``, ``MTMR/hold``, ``MTMR/free``). Bus glue around two bus-free parts,
:class:`app.control.guidance_machine.GuidanceMachine` (phases, the two-level watchdog, latches) and
:class:`app.control.guidance_cue.GuidanceCue` (eq. 18 and the capped, rate-limited cue), with its inputs in
:mod:`app.services.guidance_inputs` and its configuration on the bus in :mod:`app.services.guidance_config`.

A period runs, in the loop's own thread, as soon as a new ``MTMR/measured_js`` arrives (its subscriber, on
zenoh's network thread, stores it and wakes the loop: no timer between a state and its command); when none
came for 1.5 periods of ``settings.guidance_rate_hz``, or the moment an input turns stale, the timer runs
one (so a 100 Hz ROS stream still gets commands at the loop rate). Each period samples the newest inputs
(:mod:`app.services.guidance_inputs`); it never waits on a message or on the optimiser.

The state goes out every period on ``needleguide/guidance/state`` with the loop's timing (``stats``:
latency from the MTM sample's arrival to the command's publication; deadline misses, periods whose work
ended more than a period after what started them; rejected inputs), ``fault_kind`` and the counts of
dropouts and latched faults; every 20th one, and each change of enabled, fault kind or status at once, also
on ``needleguide/guidance/view`` for displays. The process runs real-time where permitted
(:func:`app.services.runtime.place_process`) and collects garbage only between periods.
"""

from __future__ import annotations

import argparse
import math
import queue
import sys
import threading
import time
from typing import Any

import numpy as np

from app.bus.cdr import EMPTY, JOINT_STATE, WRENCH_STAMPED
from app.bus.cdr_stream import joint_state_stream, wrench_stream
from app.bus.guidance_stream import guidance_state_json
from app.bus.messages import EmptyMsg, Stamp
from app.bus.schemas import GuidanceState, JsonCodec
from app.control import CartesianImpedance, GuidanceMode
from app.control.guidance_cue import CueOutput, GuidanceCue, SetGains, SetLimits, SetScale, SetTank
from app.control.guidance_machine import (
    Decision,
    EnableOutcome,
    FaultKind,
    GuidanceMachine,
    InputFault,
    Observation,
    Phase,
    WatchedStream,
)
from app.control.step_response import NOMINAL_Q_MTM_DEG
from app.errors import NeedleGuideError
from app.models import build_mtm_model, load_mtm
from app.services.guidance_config import Applied, config_values, gains_command, set_config
from app.services.guidance_inputs import GuidanceInputs
from app.services.runtime import GcPacer, Placement, ServiceContext, run_service
from app.services.settings import Settings
from app.sim.episode import EPISODE_GAINS, EPISODE_SAFETY

__all__ = ["GuidanceLoop", "main"]

MTM_JOINTS = 7
LOOP_JOIN_TIMEOUT_S = 2.0
TIMER_SLACK_PERIODS = 0.5  # [periods] late an MTM state may be before the timer runs a period without it
# [s] idle a late period leaves before the next one. The loop runs SCHED_FIFO above the router that shares its
# CPU (app.services.runtime): back-to-back late periods would keep that router, and this process's own network
# threads, from running, and the MTM stream would stop reaching the loop. Late periods then cost deadline
# misses, which the loop counts, not the bus. The idle is at least OVERRUN_IDLE_SHARE of the late period's own
# work: where a period costs more than the period, the network threads must still drain the 1 kHz inputs, or
# they queue in the socket and the loop acts on ever older states.
OVERRUN_IDLE_S = 2e-4
OVERRUN_IDLE_SHARE = 0.5
STALE_WAKE_MARGIN_S = 1e-5  # [s] wake just after an input turns stale (the check is "older than", strictly)
VIEW_RATE_HZ = 50.0  # needleguide/guidance/view: the state for displays (a 20 ms frame at most behind)
STREAM_LABELS = ("MTM state", "PSM state")
# The PSM's pose enters the cue only when eq. (18) is latched (the target is the optimum's, mapped through the
# coupling): a PSM gap zeroes the cue as an MTM gap does, but latches only beyond this many PSM periods (100 ms
# at the dVRK's 100 Hz, where its 3-period stale limit already equals the MTM's 30 ms latch gap).
PSM_LATCH_PERIODS = 10.0


class GuidanceLoop:
    """The guidance's bus wiring and per-period work (module docstring)."""

    def __init__(self, ctx: ServiceContext) -> None:
        from app.bus.session import SAFETY, SERVO, STATE, declare_publisher

        self.ctx = ctx
        s = ctx.settings
        self.period_s = 1.0 / s.guidance_rate_hz
        mode = GuidanceMode(s.guidance_mode)
        desc = load_mtm()
        joint_names = tuple(j.name for j in desc.joints)
        self.q_nominal = np.radians(np.array(NOMINAL_Q_MTM_DEG))
        law = CartesianImpedance(build_mtm_model(desc), gains=EPISODE_GAINS, q_rest_mtm=self.q_nominal)
        self.cue = GuidanceCue(
            law, mode=mode, limits=EPISODE_SAFETY, dt_s=self.period_s, scale=s.teleoperation_scale,
            registration=s.teleoperation_registration(),
        )  # fmt: skip
        self.cue.controller.warm_up(self.q_nominal)
        self.inputs = GuidanceInputs(ctx, joint_names, lambda message: gains_command(self, message))
        self.mtm_js, self.commands = self.inputs.mtm_js, self.inputs.commands
        mtm_spec, psm_spec = self.inputs.specs
        self.machine = GuidanceMachine(
            [
                WatchedStream(STREAM_LABELS[0], mtm_spec.name, mtm_spec.periods / mtm_spec.rate_hz),
                WatchedStream(STREAM_LABELS[1], psm_spec.name, psm_spec.periods / psm_spec.rate_hz,
                              latch_after_s=PSM_LATCH_PERIODS / psm_spec.rate_hz),
            ],
            max_link_delay_s=EPISODE_SAFETY.max_input_age_s,
        )  # fmt: skip
        robot, app = ctx.keys.robot, ctx.keys.app
        # Fixed-layout encoders: rosbags' general serialiser costs ~0.1 ms a message, a tenth of the period.
        if mode is GuidanceMode.JOINT_EFFORTS:
            self.servo_pub: Any = declare_publisher(ctx.session, robot.mtm_servo_jf, JOINT_STATE, qos=SERVO)
            self.servo_stream = joint_state_stream(joint_names, position=False, velocity=False, effort=True)
        else:
            self.servo_pub = declare_publisher(ctx.session, robot.mtm_body_servo_cf, WRENCH_STAMPED, qos=SERVO)
            self.servo_stream = wrench_stream(robot.frame_of("mtm_body_servo_cf"))
        self.hold_pub = declare_publisher(ctx.session, robot.mtm_hold, EMPTY, qos=SAFETY)
        self.free_pub = declare_publisher(ctx.session, robot.mtm_free, EMPTY, qos=SAFETY)
        self.state_pub = declare_publisher(ctx.session, app.guidance_state, JsonCodec(GuidanceState), qos=STATE)
        self.view_pub = declare_publisher(ctx.session, app.guidance_view, JsonCodec(GuidanceState), qos=STATE)
        self.view_every = max(1, round(1.0 / (self.period_s * VIEW_RATE_HZ)))
        self._viewed: tuple[bool, str | None, str] | None = None  # (enabled, fault kind, status) last viewed
        for pub in (self.servo_pub, self.hold_pub, self.free_pub, self.state_pub, self.view_pub):
            ctx.on_close(pub.close)
        self.seq = self.loops = self.deadline_misses = 0
        self.input_stamp_s: float | None = None  # stamp of the MTM state the current period used
        self.input_periods = 0  # periods started by a new MTM state
        self.timer_periods = 0  # periods started by the timer (no new MTM state, or a stream turning stale)
        self.gc = GcPacer()
        self.placement: Placement | None = None
        self.gains_refused = 0
        self.last_gains_refusal = ""

    def subscribe(self) -> None:
        from app.bus.session import declare_config

        self.inputs.subscribe()
        config = declare_config(
            self.ctx.session, self.ctx.keys.app, "guidance", get_values=lambda: config_values(self),
            set_values=lambda values: set_config(self, values), counters=self.ctx.counters,
        )  # fmt: skip
        self.ctx.on_close(config.close)

    # ------------------------------------------------------------------ commands (loop thread)
    def _apply_commands(self, now_s: float) -> None:
        while True:
            try:
                command = self.commands.get_nowait()
            except queue.Empty:
                return
            if isinstance(command, Applied):
                command.done.set()
            elif isinstance(command, SetGains | SetTank | SetLimits | SetScale):
                self.cue.apply(command)
                self.ctx.log.info("in force: %s", command)
            else:
                self._on_outcome(self.machine.command(command, self.inputs.ages(now_s)))

    def _on_outcome(self, outcome: EnableOutcome | None) -> None:
        if outcome is EnableOutcome.REFUSED:
            self.ctx.log.warning("re-enable refused: an input is still stale; the fault stays")
        elif outcome is EnableOutcome.CLEARED:
            self.ctx.log.info("re-enabled after a latched fault")
            self.free_pub.put(EmptyMsg())
        if outcome is not None and outcome is not EnableOutcome.REFUSED:
            self.cue.controller.safety.reset()

    # ------------------------------------------------------------------ one period
    def _latched(self, decision: Decision) -> None:
        self.cue.mapping = None
        self.cue.controller.safety.reset()
        self.hold_pub.put(EmptyMsg())
        self.ctx.log.error("%s; MTM told to hold, guidance_enable resumes", decision.fault)

    def _couple(self, q: Any, T_psm: Any) -> None:
        first = self.cue.registration is None
        off = self.cue.couple(q, T_psm)
        if first:
            self.ctx.log.info("registration R_c learned at the first coupling")
        elif off is not None:  # beyond the alignment tolerance the teleoperation would not even follow
            self.ctx.log.warning(
                "coupled again with the PSM %.1f deg from the orientation the MTM commands (teleoperation "
                "aligns within 10 deg): the cue pulls to where z* would be once it follows", math.degrees(off),
            )  # fmt: skip

    def step(self, now_s: float) -> tuple[CueOutput | None, Decision, float | None]:
        """Decide and compute one period: (output or None if nothing may be sent, decision, MTM arrival)."""
        self._apply_commands(now_s)
        mtm, psm = self.mtm_js.get(), self.inputs.psm_cp.get()
        self.input_stamp_s = None if mtm is None else mtm.message.stamp.to_seconds()
        target = self.inputs.current_target(now_s)
        seen = Observation(
            self.inputs.ages(now_s),
            not_ready=self.inputs.not_ready(),
            link_delay_s=None if self.input_stamp_s is None else time.time() - self.input_stamp_s,
            target_reason=target.reason if target.T_psmbase_tip is None else None,
        )
        decision = self.machine.decide(seen)
        if decision.hold:
            self._latched(decision)
        if self.machine.couple_again:
            self.cue.mapping, self.machine.couple_again = None, False
        if not decision.phase.sends or mtm is None or psm is None:
            return None, decision, None
        q = mtm.message.position
        qd = mtm.message.velocity if mtm.message.velocity.size else np.zeros(MTM_JOINTS)
        if decision.phase is Phase.DROPOUT:  # the newest state is a few periods old: zero cue, arm compensated
            self.input_stamp_s = None
            return self.cue.zero(q, qd), decision, None
        if decision.phase is Phase.OFF:
            return self.cue.zero(q, qd), decision, mtm.arrival_s
        if self.cue.mapping is None:
            self._couple(q, psm.message.to_transform())
        out = self.cue.cue(
            target.T_psmbase_tip, q, qd, state_arrival_s=mtm.arrival_s, now_s=now_s,
            wrench_hand_body=self.inputs.hand_wrench(now_s),
        )  # fmt: skip
        return out, decision, mtm.arrival_s

    def _send(self, out: CueOutput) -> None:
        if self.cue.mode is GuidanceMode.JOINT_EFFORTS:
            if out.efforts is None:
                return
            values = out.efforts
        else:
            values = np.zeros(6) if out.wrench_body is None else out.wrench_body
        self.servo_pub.put_bytes(self.servo_stream.encode(Stamp.now(), values))

    def _publish_state(self, out: CueOutput | None, decision: Decision, stats: dict[str, Any]) -> None:
        """The period's :class:`GuidanceState` on ``guidance/state`` while a subscriber matches it (zenoh's
        matching status: nobody pays for a 1 kHz stream nobody reads); every ``view_every``-th one
        (``VIEW_RATE_HZ``), and any whose enabled, fault kind or status changed, also on ``guidance/view``."""
        if decision.fault_kind is FaultKind.NAN_INPUT:
            status = "nan_input"
        elif decision.phase in (Phase.LATCHED, Phase.DROPOUT):
            status = "stale_input"
        else:
            status = out.status if out else "ok"
        enabled = out is not None and decision.fault is None
        kind = None if decision.fault_kind is None else decision.fault_kind.value
        shown = (enabled, kind, status)
        to_view = self.seq % self.view_every == 0 or shown != self._viewed
        to_state = self.state_pub.has_subscribers
        self.seq += 1
        if not (to_view or to_state):
            return
        limits = self.cue.limits
        fields = {
            "stamp": time.time(),
            "seq": self.seq - 1,
            "enabled": enabled,
            "fault": None if decision.fault is None else decision.fault[:500],
            "fault_kind": kind,
            "dropouts": self.machine.dropouts,
            "latched_faults": self.machine.latched_faults,
            "wrench": (0.0,) * 6 if out is None else tuple(out.wrench_world.tolist()),
            "distance_m": None if out is None else out.distance_m,
            "orientation_error_rad": None if out is None else out.orientation_error_rad,
            "energy_J": None if out is None or out.energy_J is None else max(0.0, out.energy_J),
            "status": status,
            "force_cap_N": limits.force_cap_N,
            "torque_cap_Nm": limits.torque_cap_Nm,
            "mode": self.cue.mode.value,
            "stats": stats,
        }
        payload = guidance_state_json(fields)
        if to_state:
            self.state_pub.put_bytes(payload)
        if to_view:
            self.view_pub.put_bytes(payload)
            self._viewed = shown

    def period(self, now_s: float) -> None:
        """Everything of one period: decide, command the master, publish the state."""
        latency = None
        try:
            out, decision, arrival_s = self.step(now_s)
            if out is not None:
                self._send(out)
                if arrival_s is not None:
                    latency = max(0.0, time.monotonic() - arrival_s)
        except NeedleGuideError as exc:  # bad numbers in an accepted message: zero cue, latched next period
            self.ctx.counters.reject(self.ctx.keys.robot.mtm_measured_js, f"guidance could not use the input: {exc}")
            self.cue.controller.safety.reset()
            why = f"input refused: {exc}"[:400]
            self.machine.command(InputFault(FaultKind.NAN_INPUT, why), ())
            out, decision = None, Decision(Phase.LATCHED, FaultKind.NAN_INPUT, why)
        stats = {  # LoopStats's fields
            "latency_s": latency,
            "compute_s": max(0.0, time.monotonic() - now_s),
            "loops": self.loops,
            "deadline_misses": self.deadline_misses,
            "rejected": self.ctx.counters.total_rejected(),
            "input_stamp": self.input_stamp_s if out is not None else None,
        }
        self._publish_state(out, decision, stats)

    def _next_timer_s(self, start_s: float) -> float:
        """When the timer runs the next period if no MTM state arrives first (monotonic [s]).

        A period after the last one, but not before (1 + TIMER_SLACK_PERIODS) periods after the newest MTM
        state, so the jitter of a 1 kHz stream does not add a period; and at the latest the moment an input
        turns stale, so the watchdog trips then and not up to a period later."""
        latest = self.mtm_js.get()
        after_input = -math.inf if latest is None else latest.arrival_s + (1.0 + TIMER_SLACK_PERIODS) * self.period_s
        timer = max(start_s + self.period_s, after_input)
        stale_at = self.inputs.watchdog.next_stale_s()
        return min(timer, stale_at + STALE_WAKE_MARGIN_S) if stale_at > start_s else timer

    def run(self) -> None:
        """The loop: a period per MTM state as it arrives, else per timer; returns when ``ctx.stop`` is set.

        A period misses its deadline when its work ends more than one period after what started it (the
        MTM state's arrival, or the timer's due time)."""
        timer_s = time.monotonic() + self.period_s
        last_work_s = 0.0
        while not self.ctx.stop.is_set():
            wait_s = timer_s - time.monotonic()
            if wait_s > 0.0:
                by_input = self.inputs.mtm_arrived.wait(wait_s)
            else:  # late: still leave the CPU (see OVERRUN_IDLE_S) before the next period
                time.sleep(max(OVERRUN_IDLE_S, OVERRUN_IDLE_SHARE * last_work_s))
                by_input = self.inputs.mtm_arrived.is_set()
            self.inputs.mtm_arrived.clear()
            start_s = time.monotonic()
            latest = self.mtm_js.get()
            due_s = latest.arrival_s if by_input and latest is not None else timer_s
            self.period(start_s)
            self.loops += 1
            if by_input:
                self.input_periods += 1
            else:
                self.timer_periods += 1
            end_s = time.monotonic()
            last_work_s = end_s - start_s
            if end_s > due_s + self.period_s:
                self.deadline_misses += 1
            timer_s = self._next_timer_s(start_s)
            self.gc.after_period(end_s, timer_s)


def _body(ctx: ServiceContext) -> None:
    loop = GuidanceLoop(ctx)
    loop.placement = ctx.placement
    loop.subscribe()
    loop.gc.start()
    failure: list[BaseException] = []

    def run() -> None:
        try:
            loop.run()
        except BaseException as exc:  # the process must exit non-zero so the launcher restarts it
            failure.append(exc)
            ctx.stop.set()

    thread = threading.Thread(target=run, name="guidance-loop", daemon=True)
    thread.start()
    while not ctx.stop.wait(0.2):  # a timed wait keeps the main thread responsive to signals
        pass
    thread.join(LOOP_JOIN_TIMEOUT_S)
    ctx.log.info("loop ran %d periods, %d deadline misses", loop.loops, loop.deadline_misses)
    if failure:
        raise failure[0]


def main(settings: Settings) -> int:
    """Run the guidance service until SIGINT/SIGTERM; returns the process exit code."""
    return run_service("guidance", settings, _body)


def _parse(argv: list[str]) -> Settings:
    parser = argparse.ArgumentParser(prog="python -m app.services.guidance", description=__doc__.splitlines()[0])
    parser.add_argument("--connect", help="Zenoh endpoint of the router (default: NEEDLEGUIDE_CONNECT or tcp/7447)")
    parser.add_argument("--mode", dest="guidance_mode", choices=[m.value for m in GuidanceMode])
    args = parser.parse_args(argv)
    return Settings(**{k: v for k, v in vars(args).items() if v is not None})


if __name__ == "__main__":
    sys.exit(main(_parse(sys.argv[1:])))
