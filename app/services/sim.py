"""The simulated dVRK service: the keys and bytes of a real dVRK behind zenoh-bridge-ros2dds.

Runs :class:`~app.sim.dvrk.SimulatedDvrk` (MTM plant, operator's hand, teleoperation, PSM) in real
time at ``settings.state_rate_hz`` (teleoperation and the PSM at ``settings.sim_psm_rate_hz``) and
publishes, with ROS 2 CDR payloads, every period the guidance loop's input, the MTM's ``measured_js``
(position, velocity, effort); at ``settings.psm_state_rate_hz`` (100 Hz, the dVRK's ROS rate) the MTM's
``body/measured_cf`` (the hand's true wrench, tip axes), ``measured_cp`` and ``gripper/measured_js`` and
the PSM's ``measured_js``, ``measured_cp``, ``jaw/measured_js``; the needle's
``measured_cp`` at 100 Hz; both arms' ``operating_state`` at 10 Hz
and on change. Each period starts on the clock with the publications (the state computed for that instant
during the period before), then applies the commands queued since and steps the physics to the next
period's instant (at most ``MAX_CATCH_UP_STEPS`` steps; beyond, steps are dropped and counted), then sleeps;
garbage is collected only in that sleep's slack (:class:`~app.services.runtime.GcPacer`).
It obeys ``MTMR/servo_jf``, ``MTMR/body/servo_cf``, ``MTMR/hold``, ``MTMR/free``, ``*/state_command``,
``PSM1/servo_cp``, ``PSM1/jaw/servo_jp``, the simulator-only hand (``needleguide/sim/hand``) and
``needleguide/command/reset``/``scenario``; its configuration is served on ``needleguide/config/sim/get|set``.

Zenoh calls the subscribers on its own threads; they only decode, check and queue. The loop thread
owns the simulation: each period it applies the queued commands in arrival order, steps, publishes.
A command the simulation cannot carry out is counted as rejected on its key and logged.

Run: ``python -m app.services.sim --connect tcp/127.0.0.1:7447`` (or ``needleguide service sim``).
"""

from __future__ import annotations

import argparse
import math
import os
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np
import pinocchio as pin

from app.bus.cdr import EMPTY, JOINT_STATE, OPERATING_STATE, POSE_STAMPED, STATE_COMMAND, WRENCH_STAMPED
from app.bus.cdr_stream import joint_state_codec, joint_state_stream, pose_stream, wrench_stream
from app.bus.codec import Checked, Codec, FrameChecked
from app.bus.messages import JointStateMsg, OperatingState, OperatingStateMsg, PoseMsg, Stamp, StringStampedMsg
from app.bus.schemas import COMMAND_MAX_BYTES, ConfigValue, JsonCodec, NeedleNudge, Reset, Scenario, SimHand
from app.bus.session import EVENT, STATE, Received, TypedPublisher
from app.errors import NeedleGuideError
from app.grasp.problem import GraspProblem
from app.kinematics.se3 import Array, transform_inverse
from app.services.runtime import GcPacer, ServiceContext, pace, run_service
from app.services.settings import Settings
from app.sim.dvrk import DvrkState, InvalidSimCommand, SimulatedDvrk
from app.sim.mtm_plant import HOLD_TIMEOUT_S, PLANT_PERIOD_S

__all__ = ["NEEDLE_RATE_HZ", "OPERATING_STATE_RATE_HZ", "ArmStatus", "SimService", "main"]

NEEDLE_RATE_HZ = 100.0  # the tracked needle: a camera tracker's rate
OPERATING_STATE_RATE_HZ = 10.0  # periodic operating_state, besides every change
MAX_CATCH_UP_STEPS = 3  # physics steps one period may run to keep simulated time with the wall clock
INBOX_LIMIT = 4096  # queued commands; beyond it the oldest are dropped (a flood, not a controller)
SCALE_RANGE = (0.0, 1.0)  # teleoperation scale: (0, 1], as Settings.teleoperation_scale

M = TypeVar("M")


# ------------------------------------------------------------------------------------- arm status


@dataclass
class ArmStatus:
    """CRTK operating state of one arm; the simulated arms start ENABLED and homed."""

    state: OperatingState = "ENABLED"
    is_homed: bool = True

    @property
    def ready(self) -> bool:
        return self.state == "ENABLED" and self.is_homed

    def apply(self, command: str) -> bool:
        """Carry out a CRTK state command; True if the state changed."""
        before = (self.state, self.is_homed)
        if command == "enable" or (command == "resume" and self.state == "PAUSED"):
            self.state = "ENABLED"
        elif command == "disable":
            self.state = "DISABLED"
        elif command == "pause" and self.state == "ENABLED":
            self.state = "PAUSED"
        elif command == "home":
            self.state, self.is_homed = "ENABLED", True  # homing powers the arm, as on the dVRK
        elif command == "unhome":
            self.is_homed = False
        return (self.state, self.is_homed) != before

    def message(self, stamp: Stamp) -> OperatingStateMsg:
        return OperatingStateMsg(stamp=stamp, state=self.state, is_homed=self.is_homed)


# ------------------------------------------------------------------------------------- codecs


def _joint_field(name: str, length: int) -> Callable[[JointStateMsg], str | None]:
    def check(message: JointStateMsg) -> str | None:
        size = getattr(message, name).size
        return None if size == length else f"{name} must have {length} entries, got {size}"

    return check


SERVO_JF = Checked(JOINT_STATE, _joint_field("effort", 7))
JAW_SERVO_JP = Checked(JOINT_STATE, _joint_field("position", 1))
HAND = JsonCodec(SimHand, COMMAND_MAX_BYTES)
RESET = JsonCodec(Reset, COMMAND_MAX_BYTES)
NUDGE = JsonCodec(NeedleNudge, COMMAND_MAX_BYTES)
SCENARIO = JsonCodec(Scenario, COMMAND_MAX_BYTES)


# ------------------------------------------------------------------------------------- streams


class StateStreams:
    """The 1 kHz publishers with their preallocated encoders (:mod:`app.bus.cdr_stream`)."""

    def __init__(self, ctx: ServiceContext, mtm_joints: Sequence[str], psm_joints: Sequence[str]) -> None:
        robot = ctx.keys.robot
        self.frames = {  # the frames the services check (app.bus.keys.RobotKeys.frame_of)
            "mtm": robot.frame_of("mtm_measured_cp"),
            "psm": robot.frame_of("psm_measured_cp"),
            "tip": robot.frame_of("mtm_body_measured_cf"),
            "needle": robot.frame_of("needle_measured_cp"),
        }
        self.mtm_js = joint_state_stream(mtm_joints)
        self.psm_js = joint_state_stream(psm_joints, effort=False)
        self.one_joint = {n: joint_state_stream([n], velocity=False, effort=False) for n in ("gripper", "jaw")}
        self.mtm_cp, self.psm_cp = pose_stream(self.frames["mtm"]), pose_stream(self.frames["psm"])
        self.needle_cp, self.wrench = pose_stream(self.frames["needle"]), wrench_stream(self.frames["tip"])
        declare = _declarer(ctx)
        self.pub = {
            "mtm_js": declare(robot.mtm_measured_js, JOINT_STATE),
            "mtm_cp": declare(robot.mtm_measured_cp, POSE_STAMPED),
            "mtm_cf": declare(robot.mtm_body_measured_cf, WRENCH_STAMPED),
            "gripper": declare(robot.mtm_gripper_measured_js, JOINT_STATE),
            "psm_js": declare(robot.psm_measured_js, JOINT_STATE),
            "psm_cp": declare(robot.psm_measured_cp, POSE_STAMPED),
            "jaw": declare(robot.psm_jaw_measured_js, JOINT_STATE),
            "needle": declare(robot.needle_measured_cp, POSE_STAMPED),
        }

    def publish(self, state: DvrkState, stamp: Stamp, *, psm: bool = True) -> None:
        """The guidance loop's input (MTM ``measured_js``) every period; the rest when ``psm``, at
        ``psm_state_rate_hz`` (the dVRK's ROS rate): the PSM's streams, the MTM's pose and gripper, and the
        hand's wrench ``body/measured_cf`` (the guidance's feed-forward of the hand, as fresh as a real
        dVRK's). Each 1 kHz message costs the simulator, the router and every subscriber a share of the
        period: one per period is the guidance's."""
        p = self.pub
        p["mtm_js"].put_bytes(
            self.mtm_js.encode(stamp, np.concatenate((state.q_mtm, state.qd_mtm, state.effort_mtm_Nm)))
        )
        if not psm:
            return
        p["mtm_cf"].put_bytes(self.wrench.encode(stamp, state.wrench_hand_tip))
        p["mtm_cp"].put_bytes(self.mtm_cp.encode(stamp, _pose_values(state.T_mtmbase_mtmtip)))
        p["gripper"].put_bytes(self.one_joint["gripper"].encode(stamp, [state.gripper_rad]))
        p["psm_js"].put_bytes(self.psm_js.encode(stamp, np.concatenate((state.q_psm, state.qd_psm))))
        p["psm_cp"].put_bytes(self.psm_cp.encode(stamp, _pose_values(state.T_psmbase_psmtip)))
        p["jaw"].put_bytes(self.one_joint["jaw"].encode(stamp, [state.jaw_rad]))

    def publish_needle(self, T_world_needle: Array, stamp: Stamp) -> None:
        self.pub["needle"].put_bytes(self.needle_cp.encode(stamp, _pose_values(T_world_needle)))

    def close(self) -> None:
        for publisher in self.pub.values():
            publisher.close()


def _declarer(ctx: ServiceContext) -> Callable[[str, Any], TypedPublisher[Any]]:
    from app.bus.session import declare_publisher

    return lambda key, codec: declare_publisher(ctx.session, key, codec, qos=STATE)


def _pose_values(T: Array) -> Array:
    """[x, y, z, qx, qy, qz, qw] of a transform, w >= 0 (as app.kinematics.se3 gives it).

    Pinocchio's (Eigen's) conversion, about 1 µs against 70 µs for se3's vectorised one, which the 1 kHz
    budget cannot pay twice a period; the tests check that both agree.
    """
    q = pin.Quaternion(np.ascontiguousarray(T[:3, :3])).normalized().coeffs()
    return np.concatenate((T[:3, 3], -q if q[3] < 0.0 else q))


# ------------------------------------------------------------------------------------- the service


@dataclass
class LoopCounts:
    periods: int = 0
    late_periods: int = 0  # periods whose work ran into the next period (its state then goes out late)
    dropped_steps: int = 0  # physics steps skipped when the loop fell too far behind the wall clock


@dataclass
class SimService:
    """The bus side of the simulated dVRK (module docstring). ``run()`` returns once ``ctx.stop`` is set."""

    ctx: ServiceContext
    core: SimulatedDvrk = field(init=False)
    counts: LoopCounts = field(default_factory=LoopCounts)
    gc: GcPacer = field(default_factory=GcPacer)

    def __post_init__(self) -> None:
        settings = self.ctx.settings
        self.scenario = settings.scenario
        self.problem = GraspProblem.from_name(self.scenario)
        self.core = self._new_core(self.problem, settings.teleoperation_scale)
        self.arms = {"mtm": ArmStatus(), "psm": ArmStatus()}
        self._inbox: deque[tuple[str, Callable[[], None]]] = deque(maxlen=INBOX_LIMIT)
        self._lock = threading.Lock()
        self._arm_changed = threading.Event()
        self._arm_changed.set()  # publish the initial operating states at once
        self._scale = self.core.scale
        self._T_world_needle = self.problem.stitch.T_world_needle(0.0)
        self.streams = StateStreams(self.ctx, self.core.plant.joint_names, [j.name for j in self.problem.psm.joints])
        self.ctx.on_close(self.streams.close)
        self._declare_state_publishers()
        self._declare_subscribers()
        self._declare_config()

    # ----------------------------------------------------------------------------- declarations

    def _declare_state_publishers(self) -> None:
        from app.bus.session import declare_publisher

        robot = self.ctx.keys.robot
        self._state_pub = {
            arm: declare_publisher(self.ctx.session, key, OPERATING_STATE, qos=EVENT)
            for arm, key in (("mtm", robot.mtm_operating_state), ("psm", robot.psm_operating_state))
        }
        for publisher in self._state_pub.values():
            self.ctx.on_close(publisher.close)

    def _subscribe(self, key: str, codec: Codec[M], handle: Callable[[M], None]) -> None:
        from app.bus.session import declare_subscriber

        def queue(received: Received[M]) -> None:
            self._queue(received.key, lambda: handle(received.message))

        # On zenoh's network thread (direct): the callback only decodes and queues, and a 1 kHz command stream
        # then costs no thread hand-off per sample.
        subscriber = declare_subscriber(self.ctx.session, key, codec, queue, counters=self.ctx.counters, direct=True)
        self.ctx.on_close(subscriber.close)

    def _declare_subscribers(self) -> None:
        robot, app, core = self.ctx.keys.robot, self.ctx.keys.app, self.core_proxy
        efforts = joint_state_codec(self.core.plant.joint_names, position=False, velocity=False)  # the guidance's
        servo_jf = Checked(efforts, SERVO_JF.check)
        self._subscribe(robot.mtm_servo_jf, servo_jf, lambda m: core().command_efforts(_fresh(m).effort))
        self._subscribe(
            robot.mtm_body_servo_cf,
            FrameChecked(WRENCH_STAMPED, robot.frame_of("mtm_body_servo_cf")),
            lambda m: core().command_body_wrench(_fresh(m).as_vector()),
        )
        self._subscribe(robot.mtm_hold, EMPTY, lambda _: core().hold())
        self._subscribe(robot.mtm_free, EMPTY, lambda _: core().free())
        servo_cp = FrameChecked(POSE_STAMPED, robot.frame_of("psm_servo_cp"))
        self._subscribe(robot.psm_servo_cp, servo_cp, lambda m: core().servo_cp(m.to_transform()))
        self._subscribe(robot.psm_jaw_servo_jp, JAW_SERVO_JP, lambda m: core().servo_jaw(float(m.position[0])))
        self._subscribe(robot.mtm_state_command, STATE_COMMAND, lambda m: self._state_command("mtm", m))
        self._subscribe(robot.psm_state_command, STATE_COMMAND, lambda m: self._state_command("psm", m))
        self._subscribe(app.sim_hand, HAND, self._hand)
        self._subscribe(app.command("reset"), RESET, lambda _: self._rebuild(self.scenario))
        self._subscribe(app.command("scenario"), SCENARIO, lambda m: self._rebuild(m.name))
        self._subscribe(app.command("needle_nudge"), NUDGE, self._nudge)

    def _new_core(self, problem: GraspProblem, scale: float) -> SimulatedDvrk:
        return SimulatedDvrk(problem, scale=scale, psm_rate_hz=self.ctx.settings.sim_psm_rate_hz)

    def core_proxy(self) -> SimulatedDvrk:
        return self.core  # looked up when the command runs: a reset replaces the core

    def _declare_config(self) -> None:
        from app.bus.session import declare_config

        handlers = declare_config(
            self.ctx.session, self.ctx.keys.app, "sim", get_values=self.config, set_values=self.set_config,
            counters=self.ctx.counters,
        )  # fmt: skip
        self.ctx.on_close(handlers.close)

    # ------------------------------------------------------------------------------- commands

    def _queue(self, key: str, action: Callable[[], None]) -> None:
        with self._lock:
            self._inbox.append((key, action))

    def _drain(self) -> None:
        while True:
            with self._lock:
                if not self._inbox:
                    return
                key, action = self._inbox.popleft()
            try:
                action()
            except (NeedleGuideError, ValueError) as exc:  # a command the simulation cannot carry out
                self.ctx.counters.reject(key, str(exc))

    def _state_command(self, arm: str, message: StringStampedMsg) -> None:
        if self.arms[arm].apply(message.string):
            self.ctx.log.info("%s %s: now %s", arm.upper(), message.string, self.arms[arm].state)
            self._arm_changed.set()
        self.core.set_ready(mtm=self.arms["mtm"].ready, psm=self.arms["psm"].ready)

    def _hand(self, message: SimHand) -> None:
        core = self.core
        if message.z is not None:
            core.hand_to_grasp(message.z, reach_duration_s=message.reach_duration_s, gripper_rad=message.gripper_rad)
        elif message.mtm_pose is not None:
            target = message.mtm_pose
            pose = PoseMsg(position=np.array(target.position_m), quaternion_xyzw=np.array(target.quaternion_xyzw))
            core.hand_to_pose(
                pose.to_transform(), reach_duration_s=message.reach_duration_s, gripper_rad=message.gripper_rad
            )
        else:
            core.release_hand()

    def _nudge(self, message: NeedleNudge) -> None:
        """Move the needle (the sim plays the tracker, and the needle's owner): the tracked pose it publishes,
        and the pose the simulated jaws close on and hand grasps aim at (:meth:`SimulatedDvrk.move_needle`)."""
        self._T_world_needle = nudged(self._T_world_needle, message)
        self.core.move_needle(transform_inverse(self.problem.stitch.T_world_base) @ self._T_world_needle)

    def _rebuild(self, scenario: str) -> None:
        """Back to the start of ``scenario`` (reset, or a scenario command); an unknown name is refused."""
        problem = GraspProblem.from_name(scenario)
        self.core = self._new_core(problem, self._scale)
        self.core.set_ready(mtm=self.arms["mtm"].ready, psm=self.arms["psm"].ready)
        self.problem, self.scenario = problem, scenario
        self._T_world_needle = problem.stitch.T_world_needle(0.0)
        self.ctx.log.info("simulation reset to scenario %s", scenario)

    # --------------------------------------------------------------------------------- config

    def config(self) -> dict[str, ConfigValue]:
        return {
            "scenario": self.scenario,
            "state_rate_hz": float(self.ctx.settings.state_rate_hz),
            "psm_rate_hz": 1.0 / (self.core.psm_every * PLANT_PERIOD_S),
            "needle_rate_hz": NEEDLE_RATE_HZ,
            "teleoperation_scale": self._scale,
            "teleoperation_enabled": self.core.teleoperation_enabled,
            "mtm_mode": str(self.core.mode),
            "periods": self.counts.periods,
            "late_periods": self.counts.late_periods,
            "dropped_steps": self.counts.dropped_steps,
            "rejected_messages": self.ctx.counters.total_rejected(),
            "placement": "not applied" if self.ctx.placement is None else self.ctx.placement.describe(),
            **self.gc.config_values(),
        }

    def set_config(self, values: Mapping[str, ConfigValue]) -> dict[str, ConfigValue]:
        """Settable: ``teleoperation_scale`` (a number in (0, 1]) and ``teleoperation_enabled`` (a bool).

        Every value is checked before any is applied; the change takes effect at the next period.
        """
        settable = ("teleoperation_enabled", "teleoperation_scale")
        for name in values:
            if name not in settable:
                where = "read-only" if name in self.config() else "unknown"
                raise ValueError(f"sim setting '{name}' is {where}; settable: {', '.join(settable)}")
        scale = _scale(values["teleoperation_scale"]) if "teleoperation_scale" in values else None
        enabled = values.get("teleoperation_enabled")
        if enabled is not None and not isinstance(enabled, bool):
            raise ValueError(f"teleoperation_enabled must be true or false, got {enabled!r}")
        key = self.ctx.keys.app.config_set("sim")
        if scale is not None:
            self._scale = scale
            self._queue(key, lambda: self.core.set_scale(scale))
        if enabled is not None:
            self._queue(key, lambda: self._set_teleoperation(enabled))
        now = self.config()
        return now if enabled is None else {**now, "teleoperation_enabled": enabled}

    def _set_teleoperation(self, enabled: bool) -> None:
        self.core.teleoperation_enabled = enabled

    # ----------------------------------------------------------------------------------- loop

    def run(self) -> None:
        period_s = 1.0 / self.ctx.settings.state_rate_hz
        needle_every = max(1, round(self.ctx.settings.state_rate_hz / NEEDLE_RATE_HZ))
        psm_every = max(1, round(self.ctx.settings.state_rate_hz / self.ctx.settings.psm_state_rate_hz))
        status_every = max(1, round(self.ctx.settings.state_rate_hz / OPERATING_STATE_RATE_HZ))
        # Each period publishes, at its start, the state computed for that instant during the period before,
        # then applies the commands queued since and steps the physics to the next period's instant: the
        # state goes out on the clock (as a robot samples its encoders), whatever the step costs, and a
        # command that arrives within a period acts at the next step, as before.
        self.gc.start()  # a full collection of the start-up heap takes ~30 ms: 30 periods without state
        start_s = time.monotonic()
        state = self.core.step()
        steps = 1  # physics steps taken (or dropped) since start_s; the state is the one due at start_s + period
        deadline = start_s + period_s
        while not self.ctx.stop.is_set():
            next_deadline = pace(period_s, deadline)
            self._publish(state, needle_every, status_every, psm_every)
            os.sched_yield()  # zenoh's sending thread, at this thread's (real-time) priority, sends them now
            self._drain()
            due = round((time.monotonic() - start_s) / PLANT_PERIOD_S) + 1 - steps
            if due > MAX_CATCH_UP_STEPS:
                self.counts.dropped_steps += due - MAX_CATCH_UP_STEPS
                steps += due - MAX_CATCH_UP_STEPS
                self.core.plant.elapse((due - MAX_CATCH_UP_STEPS) * PLANT_PERIOD_S)  # the arm's watchdog runs on
                due = MAX_CATCH_UP_STEPS
            for _ in range(due):
                state = self.core.step()
            steps += due
            self.counts.periods += 1
            now_s = time.monotonic()
            if now_s > next_deadline:  # the work ran into the next period: its state goes out late
                self.counts.late_periods += 1
            self.gc.after_period(now_s, next_deadline)
            deadline = next_deadline

    def _publish(self, state: DvrkState, needle_every: int, status_every: int, psm_every: int) -> None:
        stamp = Stamp.now()
        n = self.counts.periods
        self.streams.publish(state, stamp, psm=n % psm_every == 0)
        if n % needle_every == 0:
            self.streams.publish_needle(self._T_world_needle, stamp)
        if n % status_every == 0 or self._arm_changed.is_set():
            self._arm_changed.clear()
            for arm, publisher in self._state_pub.items():
                publisher.put(self.arms[arm].message(stamp))


def nudged(T_world_needle: Array, message: NeedleNudge) -> Array:
    """The needle pose after a nudge: a turn about its own centre, then a shift, both in world axes."""
    from app.grasp.stitch import axis_angle_matrix

    w = np.asarray(message.rotation_rad, dtype=float)
    angle = float(np.linalg.norm(w))
    R = axis_angle_matrix(w / angle, angle) if angle > 0.0 else np.eye(3)
    T = T_world_needle.copy()
    T[:3, :3] = R @ T[:3, :3]
    T[:3, 3] = T[:3, 3] + np.asarray(message.translation_m, dtype=float)
    return T


def _fresh(message: M) -> M:
    """An effort command younger than the arm's watchdog (its header stamp, this host's wall clock); an older one
    (held in a network buffer while the process was frozen) is refused, as a real arm would already hold."""
    age_s = time.time() - message.stamp.to_seconds()  # type: ignore[attr-defined]
    if age_s > HOLD_TIMEOUT_S:
        raise InvalidSimCommand(f"stale effort command: {1e3 * age_s:.0f} ms old (limit {1e3 * HOLD_TIMEOUT_S:g} ms)")
    return message


def _scale(value: ConfigValue) -> float:
    lo, hi = SCALE_RANGE
    if isinstance(value, bool) or not isinstance(value, int | float) or not (lo < float(value) <= hi):
        raise ValueError(f"teleoperation_scale must be a number in ({lo:g}, {hi:g}], got {value!r}")
    if not math.isfinite(float(value)):
        raise ValueError("teleoperation_scale must be finite")
    return float(value)


def body(ctx: ServiceContext) -> None:
    service = SimService(ctx)
    ctx.log.info(
        "simulating scenario %s at %g Hz (teleoperation scale %g)",
        service.scenario, ctx.settings.state_rate_hz, service.core.scale,
    )  # fmt: skip
    service.run()
    ctx.log.info("loop counts %s", service.counts)


def main(settings: Settings) -> int:
    """Run the simulated dVRK until SIGINT/SIGTERM; the exit code of :func:`run_service`."""
    return run_service("sim", settings, body)


def _cli(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m app.services.sim", description="the simulated dVRK service")
    parser.add_argument("--connect", help="Zenoh endpoint, e.g. tcp/127.0.0.1:7447")
    parser.add_argument("--scenario", help="scenario name, e.g. paper-exp1")
    args = parser.parse_args(argv)
    overrides = {k: v for k, v in (("connect", args.connect), ("scenario", args.scenario)) if v}
    return main(Settings(**overrides))


if __name__ == "__main__":
    raise SystemExit(_cli())
