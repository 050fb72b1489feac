"""The guidance service: the 1 kHz loop that pulls the surgeon's hand to the optimal grasp (eqs. 18, 20-22).

Start with ``python -m app.services.guidance [--connect tcp/127.0.0.1:7447] [--mode servo_jf|body/servo_cf]``
(or ``needleguide service guidance``). The only publisher of commands to the master (``MTMR/servo_jf`` or
``MTMR/body/servo_cf``, ``MTMR/hold``, ``MTMR/free``).

A period runs, in the loop's own thread, as soon as a new ``MTMR/measured_js`` arrives (its subscriber, on
zenoh's network thread, stores it and wakes the loop: no timer between a state and its command); when none
came for 1.5 periods of ``settings.guidance_rate_hz``, or the moment an input turns stale, the timer runs
one (so a 100 Hz ROS stream still gets commands at the loop rate). Each period samples the newest inputs
the subscribers stored — it never waits on a message or on the optimiser:
``MTMR/measured_js`` (and ``MTMR/body/measured_cf`` as the hand wrench w_h if fresh), ``PSM1/measured_cp``,
both arms' ``operating_state`` and the newest ``needleguide/optimiser/optimum``. The target is eq. (18):
the optimum's ``T_psmbase_tip`` mapped to the MTM with the teleoperation scale and the coupling latched at
engagement, p_c = p_mtm - R_c p_psm / scale (R_align = I), so the hand's position then maps to the PSM's
position then, as the teleoperation's latch does. The registration R_c is ``settings.teleoperation_registration_xyzw``
or, unset, R_mtm R_psm^T at the first coupling, kept for the process's life (a re-latch while the tool is
not holding the orientation the master commands would otherwise turn every target; logged when it is 10 deg
off). :class:`app.control.GuidanceController` computes the capped, rate-limited cue.

States, each period:

- waiting: MTM or PSM state never arrived (nothing is sent);
- faulted: MTM or PSM state older than ``stale_periods`` periods of its expected rate after it had been
  fresh: the cue drops to zero at once, ``MTMR/hold`` goes out once, nothing more is sent, and only a
  ``guidance_enable`` with ``enabled: true`` received while the data is fresh again clears it (``MTMR/free``
  then goes out and the coupling is latched anew); fresh data alone does not;
- link too slow: the MTM state the period would use is older than ``SafetyLimits.max_input_age_s`` (50 ms) by
  its header stamp against this host's wall clock (a delayed link, not a stopped one): latched as the watchdog
  is (zero cue, ``MTMR/hold``, resumes only on ``guidance_enable``) with a ``link delay`` fault;
- not ready: an arm is not ENABLED and homed (nothing is sent, the cue is zero);
- off (``guidance_enable`` false), no feasible target, or an optimum older than ``OPTIMUM_MAX_AGE_S`` (the
  optimiser died or hangs; it republishes every second): zero cue; in ``servo_jf`` mode the efforts still
  compensate the arm (a free master), in ``body/servo_cf`` a zero wrench is sent;
- engaged: the cue.

The state goes out every period on ``needleguide/guidance/state`` with the loop's timing (``stats``:
latency from the MTM sample's arrival to the command's publication; deadline misses, periods whose work
ended more than a period after what started them; rejected inputs). The process runs real-time where
permitted (:func:`app.services.runtime.place_process`) and collects garbage only between periods.
``enabled`` is true while the cue is live or could be (engaged); ``fault`` says why not otherwise.
Gains commands are checked by :func:`app.control.validate_gains`; a refused one is logged and counted
(``gains_refused`` in the config) and the gains in use stay.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import queue
import sys
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import pydantic_core

from app.bus.cdr import EMPTY, JOINT_STATE, OPERATING_STATE, POSE_STAMPED, WRENCH_STAMPED
from app.bus.cdr_stream import joint_state_codec, joint_state_stream, wrench_codec, wrench_stream
from app.bus.codec import FrameChecked
from app.bus.messages import EmptyMsg, JointStateMsg, OperatingStateMsg, PoseMsg, Stamp, WrenchMsg
from app.bus.schemas import (
    CommandCodec,
    ConfigValue,
    Gains,
    GuidanceEnable,
    GuidanceState,
    JsonCodec,
    Optimum,
    Payload,
    Reset,
)
from app.bus.watchdog import FreshnessWatchdog, StreamSpec
from app.control import (
    CartesianImpedance,
    EnergyTank,
    GuidanceController,
    GuidanceMode,
    ImpedanceGains,
    MasterSlaveMapping,
    validate_gains,
)
from app.control.step_response import NOMINAL_Q_MTM_DEG
from app.control.teleoperation import DEFAULT_ALIGNMENT_TOLERANCE_RAD, rotation_angle
from app.errors import NeedleGuideError
from app.kinematics.se3 import Array, make_transform, matrix_from_quaternion_xyzw
from app.models import build_mtm_model, load_mtm
from app.services.runtime import GcPacer, Placement, ServiceContext, run_service
from app.services.settings import Settings
from app.sim.episode import EPISODE_GAINS, EPISODE_SAFETY

__all__ = ["GuidanceLoop", "Target", "main"]

DVRK_ROS_RATE_HZ = 100.0  # the real dVRK publishes its ROS topics at 100 Hz by default (DVRK-FACTS.md)
MTM_JOINTS = 7
LOOP_JOIN_TIMEOUT_S = 2.0
OPTIMUM_MAX_AGE_S = 3.0  # [s] three of the optimiser's 1 s republications missed: its target is no longer trusted
TIMER_SLACK_PERIODS = 0.5  # [periods] late an MTM state may be before the timer runs a period without it
# [s] idle a late period leaves before the next one. The loop runs SCHED_FIFO above the router that shares its
# CPU (app.services.runtime): on a machine too slow for the period, back-to-back periods would keep that
# router, and this process's own network threads, from ever running, and the MTM stream would stop reaching
# the loop (seen on a 2-core machine ~3x slower than usual: the watchdog tripped 12 ms after every
# re-enable). Late periods then cost deadline misses, which the loop counts, not the bus. The idle is at
# least OVERRUN_IDLE_SHARE of the late period's own work: where a period costs more than the period, the
# network threads must still drain the 1 kHz inputs, or they queue in the socket and the loop acts on ever
# older states (seen: MTM states 0.3 -> 3.2 s old by their stamps within 20 s).
OVERRUN_IDLE_S = 2e-4
OVERRUN_IDLE_SHARE = 0.5
STALE_WAKE_MARGIN_S = 1e-5  # [s] wake just after an input turns stale (the check is "older than", strictly)
# Config the supervisor may set (app.dashboard.settings_form): the caps at most these hard ones, which the
# dashboard also enforces; a real MTM renders a few newtons, and the guidance is a cue, not a restraint.
HARD_CAPS = {"force_cap_N": 10.0, "torque_cap_Nm": 0.5}
SETTABLE = frozenset({"passivity_tank", "teleoperation_scale", *HARD_CAPS})
# [s] a config set waits this long for the loop to put it in force, so its reply (and any get after it) shows
# the values in force; the loop takes queued commands every period, so only a stalled loop runs it out.
CONFIG_APPLY_TIMEOUT_S = 1.0
VIEW_RATE_HZ = 50.0  # needleguide/guidance/view: the state for displays (a 20 ms frame at most behind)


def state_json(fields: dict[str, Any]) -> bytes:
    """The JSON of a :class:`GuidanceState` with ``fields`` (its fields, in order, ``stats`` a dict of
    :class:`LoopStats`'s), serialised by pydantic's core without building the models: two validated
    models a period cost ~40 us on a slow machine against ~6 us for this, and every field comes from the
    loop, typed and in range by construction.
    What a decoder would refuse is never sent: numbers that are not finite, or negative where the schema
    says non-negative, make the full model validate them, which raises the schema's error."""
    stats = fields["stats"]
    numbers = (*fields["wrench"], fields["stamp"], fields["force_cap_N"], fields["torque_cap_Nm"])
    optional: tuple[float | None, ...] = (fields["distance_m"], fields["orientation_error_rad"], fields["energy_J"])
    optional += (stats["latency_s"], stats["input_stamp"])
    if not (
        all(math.isfinite(v) for v in numbers)
        and all(v is None or (math.isfinite(v) and v >= 0.0) for v in optional)
        and stats["compute_s"] >= 0.0
        and min(fields["force_cap_N"], fields["torque_cap_Nm"]) > 0.0
        and len(fields["wrench"]) == 6
    ):
        return GuidanceState.model_validate(fields).model_dump_json().encode()  # raises for what is wrong
    return pydantic_core.to_json(fields)


def _bounded(name: str, value: ConfigValue, upper: float) -> float:
    """A config number in (0, upper], else ValueError naming it."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    if not 0.0 < value <= upper:
        raise ValueError(f"{name} must be in (0, {upper:g}], got {value!r}")
    return float(value)


@dataclass(frozen=True)
class Target:
    """The guidance target from the newest optimum: the PSM tool pose of z*, or why there is none."""

    T_psmbase_tip: Array | None
    reason: str | None
    z_star: tuple[float, float] | None = None
    arrival_s: float = math.inf  # when its optimum arrived (monotonic [s]); +inf: never stale (tests, no optimum)


NO_OPTIMUM = Target(None, "no optimum received yet")


def target_from_optimum(optimum: Optimum, arrival_s: float = math.inf) -> Target:
    if not optimum.feasible:
        return Target(None, f"no feasible grasp: {optimum.reason}")
    pose = optimum.T_psmbase_tip
    if pose is None:
        return Target(None, "the optimum carries no T_psmbase_tip")
    q = np.asarray(pose.quaternion_xyzw, dtype=float)
    T = make_transform(matrix_from_quaternion_xyzw(q / np.linalg.norm(q)), pose.position_m)
    return Target(T, None, optimum.z_star, arrival_s)


def cartesian_mass(law: CartesianImpedance, q_mtm: Array) -> Array:
    """Diagonal of the arm's own Cartesian inertia (J M^-1 J^T)^-1 at q: what ``body/servo_cf`` acts on."""
    import pinocchio as pin

    M = pin.crba(law.model, law.data, q_mtm)
    M = np.triu(M) + np.triu(M, 1).T
    J = law.kinematics.jacobian(q_mtm)
    inv = J @ np.linalg.solve(M, J.T)
    return np.asarray(np.diag(np.linalg.inv(inv + 1e-9 * np.eye(6))), dtype=float)


@dataclass
class _Output:
    """What one period commanded."""

    wrench_world: Array
    status: str
    efforts: Array | None = None  # servo_jf
    wrench_body: Array | None = None  # body/servo_cf
    energy_J: float | None = None
    distance_m: float | None = None
    orientation_error_rad: float | None = None


class GuidanceLoop:
    """State machine and per-period work of the guidance (module docstring)."""

    def __init__(self, ctx: ServiceContext) -> None:
        from app.bus.session import SAFETY, SERVO, STATE, Latest, declare_publisher

        self.ctx = ctx
        s = ctx.settings
        self.period_s = 1.0 / s.guidance_rate_hz
        self.mode = GuidanceMode(s.guidance_mode)
        self.scale = s.teleoperation_scale
        desc = load_mtm()
        self.joint_names = tuple(j.name for j in desc.joints)
        self.q_nominal = np.radians(np.array(NOMINAL_Q_MTM_DEG))
        self.limits = EPISODE_SAFETY
        self.law = CartesianImpedance(build_mtm_model(desc), gains=EPISODE_GAINS, q_rest_mtm=self.q_nominal)
        self.controller = GuidanceController(self.law, mode=self.mode, limits=self.limits, dt_s=self.period_s)
        self.controller.warm_up(self.q_nominal)
        robot, app = ctx.keys.robot, ctx.keys.app
        state_rate = s.state_rate_hz if s.profile == "sim" else DVRK_ROS_RATE_HZ
        psm_rate = s.psm_state_rate_hz if s.profile == "sim" else DVRK_ROS_RATE_HZ
        self.watchdog = FreshnessWatchdog(
            [
                StreamSpec(robot.mtm_measured_js, state_rate, s.stale_periods),
                StreamSpec(robot.psm_measured_cp, psm_rate, s.stale_periods),
            ]
        )
        self.hand_max_age_s = s.stale_periods / state_rate
        # A period runs as soon as a new MTM state arrives (no timer between the sample and its command);
        # without one for (1 + TIMER_SLACK_PERIODS) periods, or when a stream turns stale, the timer runs it.
        self._mtm_arrived = threading.Event()
        # The 1 kHz inputs as the simulated dVRK lays them out decode in place; any other layout (a real
        # dVRK's joint names) takes the general decoder, which accepts the same messages; a wrench in
        # another frame than the key's (RobotKeys.frame_of) is refused by both.
        self.mtm_js_codec = joint_state_codec(self.joint_names)
        self.mtm_cf_codec = wrench_codec(robot.frame_of("mtm_body_measured_cf"))
        self.mtm_js: Latest[JointStateMsg] = Latest(self.watchdog.monitor(robot.mtm_measured_js))
        self.psm_cp: Latest[PoseMsg] = Latest(self.watchdog.monitor(robot.psm_measured_cp))
        self.mtm_cf: Latest[WrenchMsg] = Latest()
        self.mtm_ready: Latest[OperatingStateMsg] = Latest()
        self.psm_ready: Latest[OperatingStateMsg] = Latest()
        self.target = NO_OPTIMUM
        self.commands: queue.SimpleQueue[tuple[str, Any]] = queue.SimpleQueue()

        # Fixed-layout encoders: rosbags' general serialiser costs ~0.1 ms a message, a tenth of the period.
        if self.mode is GuidanceMode.JOINT_EFFORTS:
            self.servo_pub: Any = declare_publisher(ctx.session, robot.mtm_servo_jf, JOINT_STATE, qos=SERVO)
            self.servo_stream = joint_state_stream(self.joint_names, position=False, velocity=False, effort=True)
        else:
            self.servo_pub = declare_publisher(ctx.session, robot.mtm_body_servo_cf, WRENCH_STAMPED, qos=SERVO)
            self.servo_stream = wrench_stream(robot.frame_of("mtm_body_servo_cf"))
        self.hold_pub = declare_publisher(ctx.session, robot.mtm_hold, EMPTY, qos=SAFETY)
        self.free_pub = declare_publisher(ctx.session, robot.mtm_free, EMPTY, qos=SAFETY)
        self.state_pub = declare_publisher(ctx.session, app.guidance_state, JsonCodec(GuidanceState), qos=STATE)
        self.view_pub = declare_publisher(ctx.session, app.guidance_view, JsonCodec(GuidanceState), qos=STATE)
        self.view_every = max(1, round(1.0 / (self.period_s * VIEW_RATE_HZ)))
        self._viewed: tuple[bool, bool, str] | None = None  # (enabled, faulted, status) last put on the view
        for pub in (self.servo_pub, self.hold_pub, self.free_pub, self.state_pub, self.view_pub):
            ctx.on_close(pub.close)

        self.armed = True  # the operator wants guidance (guidance_enable); on at start
        self.ever_fresh = False  # MTM and PSM state have been fresh since start
        self.latched_fault: str | None = None
        self.mapping: MasterSlaveMapping | None = None
        self.registration: Array | None = ctx.settings.teleoperation_registration()  # R_c of eq. 18 (_couple)
        self.couplings = 0  # times eq. (18) was latched
        self.seq = 0
        self.loops = 0
        self.input_stamp_s: float | None = None  # stamp of the MTM state the current period used
        self.deadline_misses = 0
        self.input_periods = 0  # periods started by a new MTM state
        self.timer_periods = 0  # periods started by the timer (no new MTM state, or a stream turning stale)
        self.gc = GcPacer()
        self.placement: Placement | None = None
        self.gains_refused = 0
        self.last_gains_refusal = ""
        self.enables_refused = 0
        self.tank_on = False

    # ------------------------------------------------------------------ subscriptions (zenoh threads)
    def subscribe(self) -> None:
        from app.bus.session import declare_config, declare_subscriber, watch_alive

        ctx, robot, app = self.ctx, self.ctx.keys.robot, self.ctx.keys.app
        subs: list[Any] = [
            declare_subscriber(
                ctx.session,
                robot.mtm_measured_js,
                self.mtm_js_codec,
                self._on_mtm_js,
                counters=ctx.counters,
                direct=True,
            ),
            declare_subscriber(
                ctx.session,
                robot.psm_measured_cp,
                FrameChecked(POSE_STAMPED, robot.frame_of("psm_measured_cp")),
                self.psm_cp.update,
                counters=ctx.counters,
            ),
            declare_subscriber(
                ctx.session,
                robot.mtm_body_measured_cf,
                self.mtm_cf_codec,
                self.mtm_cf.update,
                counters=ctx.counters,
                direct=True,
            ),
            declare_subscriber(
                ctx.session, robot.mtm_operating_state, OPERATING_STATE, self.mtm_ready.update, counters=ctx.counters
            ),
            declare_subscriber(
                ctx.session, robot.psm_operating_state, OPERATING_STATE, self.psm_ready.update, counters=ctx.counters
            ),
            declare_subscriber(
                ctx.session,
                app.optimiser_optimum,
                JsonCodec(Optimum),
                lambda r: setattr(self, "target", target_from_optimum(r.message, r.arrival_s)),
                counters=ctx.counters,
            ),
            declare_subscriber(
                ctx.session,
                app.commands_all,
                CommandCodec(app),
                lambda r: self._on_command(r.message),
                counters=ctx.counters,
            ),
        ]
        config = declare_config(
            ctx.session,
            app,
            "guidance",
            get_values=self.config_values,
            set_values=self._set_config,
            counters=ctx.counters,
        )
        alive = watch_alive(ctx.session, app, self._on_alive, history=False)
        for sub in subs:
            ctx.on_close(sub.close)
        ctx.on_close(config.close)
        ctx.on_close(alive.undeclare)

    def _on_alive(self, service: str, alive: bool) -> None:
        """An optimiser whose liveliness token vanished (killed: its session's link closed) leaves no target at
        once, rather than after ``OPTIMUM_MAX_AGE_S``: a restart that publishes within those 3 s would otherwise
        hide the death. A frozen optimiser keeps its token for the lease; its target turns stale by age."""
        if service == "optimiser" and not alive:
            self.target = Target(None, "optimiser gone (its liveliness token vanished); waiting for its restart")
            self.ctx.log.warning("optimiser gone: no target until it publishes again")

    def _on_mtm_js(self, received: Any) -> None:
        m: JointStateMsg = received.message
        if m.position.size != MTM_JOINTS or m.velocity.size not in (0, MTM_JOINTS):
            self.ctx.counters.reject(
                received.key,
                f"MTM state needs {MTM_JOINTS} positions and 0 or {MTM_JOINTS} velocities, "
                f"got {m.position.size} and {m.velocity.size}",
            )
            return
        self.mtm_js.update(received)
        self._mtm_arrived.set()

    def _on_command(self, message: Payload) -> None:
        if isinstance(message, Gains):
            self._on_gains(message)
        elif isinstance(message, GuidanceEnable | Reset):
            self.commands.put((type(message).__name__, message))

    def _on_gains(self, message: Gains) -> None:
        key = self.ctx.keys.app.command("gains")
        try:
            gains = ImpedanceGains(
                mass=np.array(message.mass), stiffness=np.array(message.stiffness), damping=np.array(message.damping)
            )
            apparent = None
            if self.mode is GuidanceMode.CARTESIAN_WRENCH:
                latest = self.mtm_js.get()
                apparent = cartesian_mass(self.law, self.q_nominal if latest is None else latest.message.position)
            validate_gains(gains, self.limits, dt_s=self.period_s, apparent_mass=apparent)
        except NeedleGuideError as exc:
            self.gains_refused += 1
            self.last_gains_refusal = str(exc)[:500]
            self.ctx.counters.reject(key, f"gains refused, the current gains stay: {exc}")
            return
        self.commands.put(("gains", gains))

    def config_values(self) -> dict[str, ConfigValue]:
        g = self.law.gains
        return {
            "mode": self.mode.value,
            "rate_hz": 1.0 / self.period_s,
            "teleoperation_scale": self.scale,
            "stale_periods": self.ctx.settings.stale_periods,
            "mass": [float(v) for v in g.mass],
            "stiffness": [float(v) for v in g.stiffness],
            "damping": [float(v) for v in g.damping],
            "force_cap_N": self.limits.force_cap_N,
            "torque_cap_Nm": self.limits.torque_cap_Nm,
            "gains_refused": self.gains_refused,
            "last_gains_refusal": self.last_gains_refusal,
            "enables_refused": self.enables_refused,
            "couplings": self.couplings,
            "passivity_tank": self.tank_on,
            "loops": self.loops,
            "deadline_misses": self.deadline_misses,
            "input_periods": self.input_periods,
            "timer_periods": self.timer_periods,
            "placement": "not applied" if self.placement is None else self.placement.describe(),
            **self.gc.config_values(),
        }

    def _set_config(self, values: Mapping[str, ConfigValue]) -> dict[str, ConfigValue]:
        """Settable: ``passivity_tank`` (bool), ``force_cap_N`` / ``torque_cap_Nm`` (positive, at most the
        hard caps, and the gains in force must stay valid under them), ``teleoperation_scale`` (0, 1], which
        must match the arm's (eq. 18 is latched again at the next period). All checked before any applies; the
        reply comes once the loop has put them in force (its next period), so it and any get after it show them."""
        unknown = sorted(set(values) - SETTABLE)
        if unknown:
            raise ValueError(f"cannot set {unknown} here; settable: {sorted(SETTABLE)} (gains: command/gains)")
        if "passivity_tank" in values and not isinstance(values["passivity_tank"], bool):
            raise ValueError("passivity_tank must be true or false")
        caps = {k: _bounded(k, values[k], HARD_CAPS[k]) for k in HARD_CAPS if k in values}
        limits = dataclasses.replace(self.limits, **caps) if caps else None
        if limits is not None:
            try:
                validate_gains(self.law.gains, limits, dt_s=self.period_s)
            except NeedleGuideError as exc:
                raise ValueError(f"the gains in force do not fit those caps: {exc}") from exc
        scale = (
            _bounded("teleoperation_scale", values["teleoperation_scale"], 1.0)
            if "teleoperation_scale" in values
            else None
        )
        if "passivity_tank" in values:
            self.commands.put(("tank", values["passivity_tank"]))
        if limits is not None:
            self.commands.put(("limits", limits))
        if scale is not None:
            self.commands.put(("scale", scale))
        applied = threading.Event()
        self.commands.put(("applied", applied))  # set by the loop once everything queued before it is in force
        if applied.wait(CONFIG_APPLY_TIMEOUT_S):
            return self.config_values()
        self.ctx.log.warning("config %s queued, not yet in force after %.1f s", dict(values), CONFIG_APPLY_TIMEOUT_S)
        return {**self.config_values(), **values}

    # ------------------------------------------------------------------ commands (loop thread)
    def _apply_commands(self, now_s: float) -> None:
        while True:
            try:
                kind, item = self.commands.get_nowait()
            except queue.Empty:
                return
            if kind == "gains":
                self.law.gains = item
                self.ctx.log.info(
                    "gains now mass %s, stiffness %s, damping %s", item.mass, item.stiffness, item.damping
                )
            elif kind == "tank":
                self.tank_on = bool(item)
                self.controller.tank = EnergyTank() if self.tank_on else None
            elif kind == "limits":
                self.limits = self.controller.safety.limits = item
                self.ctx.log.info("caps now %.3g N, %.3g N·m", item.force_cap_N, item.torque_cap_Nm)
            elif kind == "scale":
                self.scale, self.mapping = float(item), None  # eq. 18 latched again with the new scale
                self.ctx.log.info("teleoperation scale now %.3g", self.scale)
            elif kind == "applied":
                item.set()
            elif isinstance(item, GuidanceEnable):
                self._on_enable(item.enabled, now_s)
            elif isinstance(item, Reset):
                self.mapping = None  # re-latched at the next period
                self.controller.safety.reset()

    def _on_enable(self, enabled: bool, now_s: float) -> None:
        if not enabled:
            self.armed, self.mapping = False, None
            return
        if self.latched_fault is not None:
            stale = self.watchdog.stale(now_s)
            if stale:
                self.enables_refused += 1
                self.ctx.log.warning("re-enable refused: %s still stale; the fault stays", ", ".join(stale))
                return
            self.ctx.log.info("re-enabled after: %s", self.latched_fault)
            self.latched_fault = None
            self.free_pub.put(EmptyMsg())
        self.armed, self.mapping = True, None
        self.controller.safety.reset()

    # ------------------------------------------------------------------ one period
    def _trip(self, stale: tuple[str, ...], now_s: float) -> None:
        ages = ", ".join(f"{n} {1e3 * self.watchdog.monitor(n).age_s(now_s):.1f} ms" for n in stale)
        last = [self.ctx.counters.get(n).last_reason for n in stale]
        why = "; last rejection: " + str(last[0]) if last and last[0] else ""
        self.latched_fault = f"watchdog: stale {ages} (limit {self.ctx.settings.stale_periods} periods){why}"
        self.mapping = None
        self.controller.safety.reset()
        self.hold_pub.put(EmptyMsg())
        self.ctx.log.error("%s; MTM told to hold, guidance_enable resumes", self.latched_fault)

    def _trip_link(self, delay_s: float) -> None:
        limit = self.limits.max_input_age_s
        self.latched_fault = f"link delay: MTM state {1e3 * delay_s:.0f} ms old by its stamp (limit {1e3 * limit:g} ms)"
        self.mapping = None
        self.controller.safety.reset()
        self.hold_pub.put(EmptyMsg())
        self.ctx.log.error("%s; MTM told to hold, guidance_enable resumes", self.latched_fault)

    def _current_target(self, now_s: float) -> Target:
        """The newest optimum's target, or none once it is older than ``OPTIMUM_MAX_AGE_S``."""
        target = self.target  # read once: the optimum callback may replace it at any time
        age_s = now_s - target.arrival_s
        if target.T_psmbase_tip is not None and age_s > OPTIMUM_MAX_AGE_S:
            why = f"optimum stale: the newest is {age_s:.1f} s old (limit {OPTIMUM_MAX_AGE_S:g} s; optimiser silent)"
            return Target(None, why)
        return target

    def _not_ready(self) -> str | None:
        for name, latest in (("MTM", self.mtm_ready), ("PSM", self.psm_ready)):
            got = latest.get()
            if got is None:
                return f"no {name} operating_state yet"
            if not got.message.ready:
                return f"{name} not ready ({got.message.state}, homed={got.message.is_homed})"
        return None

    def _compensation_only(self, q: Array, qd: Array, w_h: Array | None) -> _Output:
        """Zero cue; in effort mode the law still renders the master free (gravity and friction compensated)."""
        self.controller.safety.reset()
        if self.mode is GuidanceMode.CARTESIAN_WRENCH:
            return _Output(np.zeros(6), "ok", wrench_body=np.zeros(6))
        T_tip = self.law.kinematics.tip_pose(q)
        step = self.law.joint_efforts(q, qd, T_tip, wrench_guidance_world=np.zeros(6), wrench_hand_world=w_h)
        return _Output(np.zeros(6), "ok", efforts=step.efforts_mtm_Nm)

    def _hand_wrench(self, now_s: float) -> Array | None:
        got = self.mtm_cf.get()
        if got is None or now_s - got.arrival_s > self.hand_max_age_s:
            return None
        return got.message.as_vector()

    def _hand_world(self, w_body: Array | None, T_tip: Array) -> Array | None:
        if w_body is None:
            return None
        R = T_tip[:3, :3]
        return np.concatenate((R @ w_body[:3], R @ w_body[3:]))

    def _engaged(self, target: Target, q: Array, qd: Array, arrival_s: float, now_s: float) -> _Output:
        T_tip = self.law.kinematics.tip_pose(q)
        w_h = self._hand_world(self._hand_wrench(now_s), T_tip)
        if target.T_psmbase_tip is None or self.mapping is None:
            return self._compensation_only(q, qd, w_h)
        T_goal = self.mapping.mtm_from_psm(target.T_psmbase_tip)
        cmd = self.controller.update(
            q_mtm=q, qd_mtm=qd, state_stamp_s=arrival_s, T_base_target=T_goal,
            target_stamp_s=now_s, now_s=now_s, wrench_hand_world=w_h,
        )  # fmt: skip
        return _Output(
            cmd.wrench_tip_world,
            cmd.status.value,
            efforts=cmd.efforts_mtm_Nm,
            wrench_body=cmd.wrench_tip_body,
            energy_J=cmd.tank_energy_J,
            distance_m=float(np.linalg.norm(T_tip[:3, 3] - T_goal[:3, 3])),
            orientation_error_rad=rotation_angle(T_tip[:3, :3] @ T_goal[:3, :3].T),
        )

    def step(self, now_s: float) -> tuple[_Output | None, str | None, float | None]:
        """Decide and compute one period: (output or None if nothing may be sent, fault, MTM arrival)."""
        self._apply_commands(now_s)
        if self.latched_fault is not None:
            return None, self.latched_fault, None
        stale = self.watchdog.stale(now_s)
        if stale:
            if self.ever_fresh:
                self._trip(stale, now_s)
                return None, self.latched_fault, None
            return None, "waiting for " + ", ".join(stale), None
        self.ever_fresh = True
        mtm, psm = self.mtm_js.get(), self.psm_cp.get()
        if mtm is None or psm is None:  # cannot be fresh without a sample; kept for the type checker
            return None, "waiting for MTM and PSM state", None
        not_ready = self._not_ready()
        if not_ready is not None:
            self.mapping = None
            return None, not_ready, None
        self.input_stamp_s = mtm.message.stamp.to_seconds()
        delay_s = time.time() - self.input_stamp_s
        if delay_s > self.limits.max_input_age_s:
            self._trip_link(delay_s)
            return None, self.latched_fault, None
        q = mtm.message.position
        qd = mtm.message.velocity if mtm.message.velocity.size else np.zeros(MTM_JOINTS)
        if not self.armed:
            out = self._compensation_only(q, qd, None)
            return out, "guidance off (send guidance_enable to switch it on)", mtm.arrival_s
        if self.mapping is None:
            self._couple(self.law.kinematics.tip_pose(q), psm.message.to_transform())
        target = self._current_target(now_s)
        out = self._engaged(target, q, qd, mtm.arrival_s, now_s)
        fault = None if target.T_psmbase_tip is not None and self.mapping is not None else f"no target: {target.reason}"
        return out, fault, mtm.arrival_s

    def _couple(self, T_mtm: Array, T_psm: Array) -> None:
        """Latch eq. (18) where the arms are now, through the registration: the configured one, else the one
        learned at the first coupling (at start the PSM holds the orientation the MTM commands). Re-learning
        R_c at every re-latch would bake whatever orientation the PSM failed to follow then (a wrist at its
        limit, a lagging tool) into the rotation that also maps every position: the hand would then be pulled
        to a pose that does not command z*."""
        learned = self.registration is None
        self.mapping = MasterSlaveMapping.latched(T_mtm, T_psm, self.scale, self.registration)
        self.registration = self.mapping.R_mtmbase_psmbase
        self.couplings += 1
        if learned:
            self.ctx.log.info("registration R_c learned at the first coupling")
            return
        off = rotation_angle(self.mapping.mtm_from_psm(T_psm)[:3, :3].T @ T_mtm[:3, :3])
        if off > DEFAULT_ALIGNMENT_TOLERANCE_RAD:  # beyond it the teleoperation would not even follow
            self.ctx.log.warning(
                "coupled again with the PSM %.1f deg from the orientation the MTM commands (teleoperation "
                "aligns within 10 deg): the cue pulls to where z* would be once it follows",
                math.degrees(off),
            )

    def _send(self, out: _Output) -> None:
        if self.mode is GuidanceMode.JOINT_EFFORTS:
            if out.efforts is None:
                return
            values = out.efforts
        else:
            values = np.zeros(6) if out.wrench_body is None else out.wrench_body
        self.servo_pub.put_bytes(self.servo_stream.encode(Stamp.now(), values))

    def _publish_state(self, out: _Output | None, fault: str | None, stats: dict[str, Any]) -> None:
        """The period's :class:`GuidanceState` (:func:`state_json`) on ``guidance/state``; every ``view_every``-th
        one (``VIEW_RATE_HZ``), and any whose enabled, fault presence or status changed, also on ``guidance/view``."""
        status = "stale_input" if out is None and self.latched_fault else (out.status if out else "ok")
        enabled = out is not None and fault is None
        fields = {
            "stamp": time.time(),
            "seq": self.seq,
            "enabled": enabled,
            "fault": None if fault is None else fault[:500],
            "wrench": (0.0,) * 6 if out is None else tuple(out.wrench_world.tolist()),
            "distance_m": None if out is None else out.distance_m,
            "orientation_error_rad": None if out is None else out.orientation_error_rad,
            "energy_J": None if out is None or out.energy_J is None else max(0.0, out.energy_J),
            "status": status,
            "force_cap_N": self.limits.force_cap_N,
            "torque_cap_Nm": self.limits.torque_cap_Nm,
            "mode": self.mode.value,
            "stats": stats,
        }
        payload = state_json(fields)
        self.state_pub.put_bytes(payload)
        shown = (enabled, fault is not None, status)
        if self.seq % self.view_every == 0 or shown != self._viewed:
            self.view_pub.put_bytes(payload)
            self._viewed = shown
        self.seq += 1

    def period(self, now_s: float) -> None:
        """Everything of one period: decide, command the master, publish the state."""
        latency = None
        self.input_stamp_s = None
        try:
            out, fault, arrival_s = self.step(now_s)
            if out is not None:
                self._send(out)
                if arrival_s is not None:
                    latency = max(0.0, time.monotonic() - arrival_s)
        except NeedleGuideError as exc:  # bad numbers in an accepted message: zero cue, keep running
            self.ctx.counters.reject(self.ctx.keys.robot.mtm_measured_js, f"guidance could not use the input: {exc}")
            self.controller.safety.reset()
            out, fault = None, f"input refused: {exc}"
        stats = {  # LoopStats's fields
            "latency_s": latency,
            "compute_s": max(0.0, time.monotonic() - now_s),
            "loops": self.loops,
            "deadline_misses": self.deadline_misses,
            "rejected": self.ctx.counters.total_rejected(),
            "input_stamp": self.input_stamp_s if out is not None else None,
        }
        self._publish_state(out, fault, stats)

    def _next_timer_s(self, start_s: float) -> float:
        """When the timer runs the next period if no MTM state arrives first (monotonic [s]).

        A period after the last one, but not before (1 + TIMER_SLACK_PERIODS) periods after the newest MTM
        state, so the jitter of a 1 kHz stream does not add a period; and at the latest the moment an input
        turns stale, so the watchdog trips then and not up to a period later."""
        latest = self.mtm_js.get()
        after_input = -math.inf if latest is None else latest.arrival_s + (1.0 + TIMER_SLACK_PERIODS) * self.period_s
        timer = max(start_s + self.period_s, after_input)
        stale_at = self.watchdog.next_stale_s()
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
                by_input = self._mtm_arrived.wait(wait_s)
            else:  # late: still leave the CPU (see OVERRUN_IDLE_S) before the next period
                time.sleep(max(OVERRUN_IDLE_S, OVERRUN_IDLE_SHARE * last_work_s))
                by_input = self._mtm_arrived.is_set()
            self._mtm_arrived.clear()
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
