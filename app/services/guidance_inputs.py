"""What the guidance loop reads: its subscriptions and the newest of each input, on zenoh's threads.

Each period samples the newest inputs stored here — it never waits on a message or on the optimiser:
``MTMR/measured_js`` (and ``MTMR/body/measured_cf`` as the hand wrench if fresh), ``PSM1/measured_cp``, both
arms' ``operating_state`` and the newest ``needleguide/optimiser/optimum`` (eq. 18's target, no longer
trusted once older than ``OPTIMUM_MAX_AGE_S``). The MTM state's subscriber wakes the loop. Commands, and the
faults these callbacks see (a non-finite MTM state, the optimiser's or the driver's liveliness token gone),
are queued for the loop's thread (:data:`LoopCommand`).
"""

from __future__ import annotations

import math
import queue
import threading
from collections.abc import Callable
from typing import Any

import numpy as np

from app.bus.cdr import OPERATING_STATE, POSE_STAMPED
from app.bus.cdr_stream import joint_state_codec, wrench_codec
from app.bus.codec import FrameChecked
from app.bus.errors import NonFiniteRejected
from app.bus.messages import JointStateMsg, OperatingStateMsg, PoseMsg, WrenchMsg
from app.bus.schemas import CommandCodec, Gains, GuidanceEnable, JsonCodec, Optimum, Payload, Reset
from app.bus.watchdog import FreshnessWatchdog, StreamSpec
from app.control.guidance_cue import CueSetting, Target
from app.control.guidance_machine import Enable, FaultKind, InputFault, MachineCommand, ResetCoupling
from app.kinematics.se3 import make_transform, matrix_from_quaternion_xyzw
from app.services.guidance_config import Applied
from app.services.runtime import ServiceContext

__all__ = ["DVRK_ROS_RATE_HZ", "GuidanceInputs", "LoopCommand", "target_from_optimum"]

DVRK_ROS_RATE_HZ = 100.0  # the dVRK publishes its ROS topics at 100 Hz by default (its console's publish rate)
MTM_JOINTS = 7
OPTIMUM_MAX_AGE_S = 3.0  # [s] three of the optimiser's 1 s republications missed: its target is no longer trusted
DRIVER = "sim"  # the service whose liveliness is the robot driver's (the simulated dVRK)
LoopCommand = MachineCommand | CueSetting | Applied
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


class _NanWatch:
    """The MTM state's codec, telling the loop of every non-finite state it refuses (which latches a fault)."""

    def __init__(self, codec: Any, on_nan: Callable[[InputFault], None]) -> None:
        self.codec, self.on_nan = codec, on_nan
        self.type_name, self.max_bytes, self.encoding = codec.type_name, codec.max_bytes, codec.encoding

    def encode(self, message: JointStateMsg) -> bytes:
        return bytes(self.codec.encode(message))

    def decode(self, payload: bytes, *, key: str) -> JointStateMsg:
        try:
            return self.codec.decode(payload, key=key)
        except NonFiniteRejected as exc:
            self.on_nan(InputFault(FaultKind.NAN_INPUT, f"non-finite MTM state refused: {exc.reason}"[:400]))
            raise


class GuidanceInputs:
    """The newest of each input, the freshness watchdog over the MTM and PSM state, the command queue."""

    def __init__(
        self, ctx: ServiceContext, joint_names: tuple[str, ...], on_gains: Callable[[Gains], CueSetting | None]
    ) -> None:
        from app.bus.session import Latest

        self.ctx, self.on_gains = ctx, on_gains
        s, robot = ctx.settings, ctx.keys.robot
        state_rate = s.state_rate_hz if s.profile == "sim" else DVRK_ROS_RATE_HZ
        psm_rate = s.psm_state_rate_hz if s.profile == "sim" else DVRK_ROS_RATE_HZ
        self.specs = (
            StreamSpec(robot.mtm_measured_js, state_rate, s.stale_periods),
            StreamSpec(robot.psm_measured_cp, psm_rate, s.stale_periods),
        )
        self.watchdog = FreshnessWatchdog(self.specs)
        # The hand's wrench comes at the arm's ROS rate (a real dVRK's 100 Hz, which the simulator keeps):
        # stale after three of those periods.
        self.hand_max_age_s = s.stale_periods / psm_rate
        self.mtm_arrived = threading.Event()
        self.commands: queue.SimpleQueue[LoopCommand] = queue.SimpleQueue()
        # The 1 kHz inputs as the simulated dVRK lays them out decode in place; any other layout (a real
        # dVRK's joint names) takes the general decoder, which accepts the same messages; a wrench in
        # another frame than the key's (RobotKeys.frame_of) is refused by both.
        self.mtm_js_codec = _NanWatch(joint_state_codec(joint_names), self.commands.put)
        self.mtm_cf_codec = wrench_codec(robot.frame_of("mtm_body_measured_cf"))
        self.mtm_js: Latest[JointStateMsg] = Latest(self.watchdog.monitor(robot.mtm_measured_js))
        self.psm_cp: Latest[PoseMsg] = Latest(self.watchdog.monitor(robot.psm_measured_cp))
        self.mtm_cf: Latest[WrenchMsg] = Latest()
        self.mtm_ready: Latest[OperatingStateMsg] = Latest()
        self.psm_ready: Latest[OperatingStateMsg] = Latest()
        self.target = NO_OPTIMUM

    def subscribe(self) -> None:
        from app.bus.session import declare_subscriber, watch_alive

        ctx, robot, app, c = self.ctx, self.ctx.keys.robot, self.ctx.keys.app, self.ctx.counters
        subs: list[Any] = [
            declare_subscriber(ctx.session, robot.mtm_measured_js, self.mtm_js_codec, self._on_mtm_js, counters=c,
                               direct=True),
            declare_subscriber(ctx.session, robot.psm_measured_cp,
                               FrameChecked(POSE_STAMPED, robot.frame_of("psm_measured_cp")), self.psm_cp.update,
                               counters=c),
            declare_subscriber(ctx.session, robot.mtm_body_measured_cf, self.mtm_cf_codec, self.mtm_cf.update,
                               counters=c, direct=True),
            declare_subscriber(ctx.session, robot.mtm_operating_state, OPERATING_STATE, self.mtm_ready.update,
                               counters=c),
            declare_subscriber(ctx.session, robot.psm_operating_state, OPERATING_STATE, self.psm_ready.update,
                               counters=c),
            declare_subscriber(ctx.session, app.optimiser_optimum, JsonCodec(Optimum),
                               lambda r: setattr(self, "target", target_from_optimum(r.message, r.arrival_s)),
                               counters=c),
            declare_subscriber(ctx.session, app.commands_all, CommandCodec(app), lambda r: self._on_command(r.message),
                               counters=c),
        ]  # fmt: skip
        alive = watch_alive(ctx.session, app, self._on_alive, history=False)
        for sub in subs:
            ctx.on_close(sub.close)
        ctx.on_close(alive.undeclare)

    def _on_alive(self, service: str, alive: bool) -> None:
        """A driver or optimiser whose liveliness token vanished (killed: its session's link closed) latches a
        fault at once: for the optimiser, rather than after ``OPTIMUM_MAX_AGE_S`` (a restart that publishes
        within those 3 s would otherwise hide the death). A frozen optimiser keeps its token for the lease; its
        target turns stale by age."""
        if alive:
            return
        if service == "optimiser":
            self.target = Target(None, "optimiser gone (its liveliness token vanished); waiting for its restart")
            self.commands.put(InputFault(FaultKind.OPTIMISER_GONE, "optimiser gone: its liveliness token vanished"))
            self.ctx.log.warning("optimiser gone: no target until it publishes again")
        elif service == DRIVER:
            self.commands.put(InputFault(FaultKind.DRIVER_LOST, "driver lost: the sim's liveliness token vanished"))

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
        self.mtm_arrived.set()

    def _on_command(self, message: Payload) -> None:
        if isinstance(message, Gains):
            command = self.on_gains(message)
            if command is not None:
                self.commands.put(command)
        elif isinstance(message, GuidanceEnable):
            self.commands.put(Enable(message.enabled))
        elif isinstance(message, Reset):
            self.commands.put(ResetCoupling())

    # ------------------------------------------------------------------ read by the loop
    def ages(self, now_s: float) -> tuple[float, ...]:
        """Age [s] of the newest MTM and PSM state (+inf: never arrived), in the order of ``specs``."""
        return tuple(self.watchdog.monitor(spec.name).age_s(now_s) for spec in self.specs)

    def current_target(self, now_s: float) -> Target:
        """The newest optimum's target, or none once it is older than ``OPTIMUM_MAX_AGE_S``."""
        target = self.target  # read once: the optimum callback may replace it at any time
        age_s = now_s - target.arrival_s
        if target.T_psmbase_tip is not None and age_s > OPTIMUM_MAX_AGE_S:
            why = f"optimum stale: the newest is {age_s:.1f} s old (limit {OPTIMUM_MAX_AGE_S:g} s; optimiser silent)"
            return Target(None, why)
        return target

    def not_ready(self) -> str | None:
        for name, latest in (("MTM", self.mtm_ready), ("PSM", self.psm_ready)):
            got = latest.get()
            if got is None:
                return f"no {name} operating_state yet"
            if not got.message.ready:
                return f"{name} not ready ({got.message.state}, homed={got.message.is_homed})"
        return None

    def hand_wrench(self, now_s: float) -> Any:
        """The hand's wrench in tip axes [N, N·m] if fresh, else None."""
        got = self.mtm_cf.get()
        if got is None or now_s - got.arrival_s > self.hand_max_age_s:
            return None
        return got.message.as_vector()
