"""The guidance service as a real OS process on a real Zenoh bus, with the test playing the dVRK and the optimiser.

The robot side is a 1 kHz thread here: MTMR/measured_js, PSM1/measured_cp and PSM1/measured_js at 1 kHz,
both operating states at 10 Hz. Every wait is on a received message (or a config reply), never a fixed sleep.
"""

from __future__ import annotations

import itertools
import math
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh

from app.bus.cdr import EMPTY, JOINT_STATE, OPERATING_STATE, POSE_STAMPED, typestore
from app.bus.counters import MessageCounters
from app.bus.errors import RemoteError
from app.bus.keys import AppKeys, RobotKeys
from app.bus.messages import EmptyMsg, JointStateMsg, OperatingStateMsg, PoseMsg, Stamp
from app.bus.schemas import (
    Branch,
    CommandCodec,
    Gains,
    GuidanceEnable,
    GuidanceState,
    JsonCodec,
    Optimum,
    Payload,
    Pose,
)
from app.bus.session import (
    EVENT,
    STATE,
    declare_alive,
    declare_publisher,
    declare_subscriber,
    get_config,
    open_session,
    set_config,
    wait_for_queryable,
)
from app.control import CartesianImpedance, MasterSlaveMapping
from app.control.guidance_machine import DVRK_HARDWARE_WATCHDOG_S, FaultKind
from app.control.step_response import NOMINAL_Q_MTM_DEG
from app.kinematics.se3 import make_transform
from app.models import build_mtm_model, load_mtm
from app.services.runtime import pace, place_process
from app.services.settings import Settings
from app.sim.episode import EPISODE_GAINS, EPISODE_SAFETY
from tests.services.support import EVENT_TIMEOUT_S, START_TIMEOUT_S, Inbox, ServiceProcess

ROBOT = RobotKeys()
APP = AppKeys()
# The robot side plays its state at 200 Hz (the guidance loop itself stays at 1 kHz): the watchdog's
# three periods are then 15 ms, which this loaded 2-core test machine holds without tripping on its own.
# The 1 kHz case is measured by `needleguide bench bus`.
STATE_RATE_HZ = 200.0
GUIDANCE_RATE_HZ = 1000.0  # this test's loop runs at the product's rate, whatever tests/conftest.py sets
PERIOD_S = 1.0 / STATE_RATE_HZ
CAP_N = EPISODE_SAFETY.force_cap_N
Q_MTM = np.radians(np.array(NOMINAL_Q_MTM_DEG))
T_PSM = make_transform(np.eye(3), [0.01, -0.02, -0.12])  # PSM tool tip in the PSM base [m]
SCALE = 0.2  # the teleoperation scale the service runs with (Settings' default)
TARGET_OFFSET_PSM_M = np.array([0.01, 0.0, 0.0])  # z* 10 mm away: 50 mm at the MTM (scale 0.2), 5 N raw, capped
WATCHDOG_SLACK_S = 0.1  # scheduling slack allowed on a loaded 2-core machine beyond the 3 periods


def _joint_state_payload(position: np.ndarray, names: tuple[str, ...]) -> bytes:
    return JOINT_STATE.encode(
        JointStateMsg(stamp=Stamp.now(), name=names, position=position, velocity=np.zeros_like(position))
    )


def _nan_joint_state_payload(names: tuple[str, ...]) -> bytes:
    """What our own JointStateMsg refuses to build: a ROS message with NaN positions, serialised by rosbags."""
    store = typestore()
    msg_type, header_type, time_type = (
        store.types["sensor_msgs/msg/JointState"],
        store.types["std_msgs/msg/Header"],
        store.types["builtin_interfaces/msg/Time"],
    )
    header = header_type(stamp=time_type(sec=1, nanosec=0), frame_id="")
    message = msg_type(
        header=header, name=list(names), position=np.full(7, np.nan), velocity=np.zeros(7), effort=np.zeros(0)
    )
    return bytes(store.serialize_cdr(message, "sensor_msgs/msg/JointState"))


class RobotPlayer:
    """The dVRK side at 1 kHz in a thread; the MTM stream can stop or turn to NaN (``mode``)."""

    def __init__(self, session: zenoh.Session, names: tuple[str, ...]) -> None:
        self.names = names
        self.payloads = {"good": _joint_state_payload(Q_MTM, names), "nan": _nan_joint_state_payload(names)}
        self.mode = "good"  # good | nan | stop
        self.set_psm_yaw(0.0)
        self.psm_js = _joint_state_payload(np.zeros(6), tuple(f"j{i}" for i in range(6)))
        self.ready = OPERATING_STATE.encode(OperatingStateMsg(state="ENABLED", is_homed=True))
        self.pubs: dict[str, Any] = {
            "mtm": declare_publisher(session, ROBOT.mtm_measured_js, JOINT_STATE, qos=STATE),
            "psm_cp": declare_publisher(session, ROBOT.psm_measured_cp, POSE_STAMPED, qos=STATE),
            "psm_js": declare_publisher(session, ROBOT.psm_measured_js, JOINT_STATE, qos=STATE),
            "mtm_os": declare_publisher(session, ROBOT.mtm_operating_state, OPERATING_STATE, qos=EVENT),
            "psm_os": declare_publisher(session, ROBOT.psm_operating_state, OPERATING_STATE, qos=EVENT),
        }
        self.last_mtm_put_s = 0.0
        self.gaps = 0  # MTM gaps longer than the watchdog's 3 periods (scheduling on a loaded machine)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="robot-player", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        next_deadline = time.monotonic()
        k = 0
        while not self._stop.is_set():
            mode = self.mode
            if mode != "stop":
                # A good sample is stamped as it is sent: the guidance refuses MTM state older than 50 ms by its stamp.
                payload = _joint_state_payload(Q_MTM, self.names) if mode == "good" else self.payloads[mode]
                self.pubs["mtm"].put_bytes(payload)
                now = time.monotonic()
                self.gaps += now - self.last_mtm_put_s > 3 * PERIOD_S
                self.last_mtm_put_s = now
            self.pubs["psm_cp"].put_bytes(self.psm_cp)
            self.pubs["psm_js"].put_bytes(self.psm_js)
            if k % 100 == 0:
                self.pubs["mtm_os"].put_bytes(self.ready)
                self.pubs["psm_os"].put_bytes(self.ready)
            k += 1
            next_deadline = pace(PERIOD_S, next_deadline)

    def set_psm_yaw(self, yaw_rad: float) -> None:
        """Report the PSM at T_PSM turned by ``yaw_rad`` about the base z (a tool not holding its orientation)."""
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        T = make_transform(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), T_PSM[:3, 3])
        self.psm_cp = POSE_STAMPED.encode(
            PoseMsg.from_transform(T, stamp=Stamp.now(), frame_id=ROBOT.frame_of("psm_measured_cp"))
        )

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        for pub in self.pubs.values():
            pub.close()


class PlayerProcess:
    """The :class:`RobotPlayer` in its own OS process, so the test's subscribers do not share its GIL.

    Controlled through stdin (``good``, ``nan``, ``stop``); each command is acknowledged on stdout with
    the monotonic time (system-wide on Linux) of the last MTM sample sent before it took effect.
    """

    def __init__(self, endpoint: str) -> None:
        self.process = subprocess.Popen(
            [sys.executable, "-m", "tests.services.test_guidance_service", endpoint],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, bufsize=1,
            cwd=Path(__file__).resolve().parents[2],
        )  # fmt: skip
        assert self.process.stdout is not None
        if self.process.stdout.readline().strip() != "ready":
            raise AssertionError("the robot player did not start")

    def set(self, mode: str) -> float:
        """Switch the MTM stream; returns the time of the last sample sent in the previous mode."""
        assert self.process.stdin is not None and self.process.stdout is not None
        self.process.stdin.write(mode + "\n")
        self.process.stdin.flush()
        return float(self.process.stdout.readline().split()[1])

    def psm_yaw(self, degrees: float) -> None:
        """Report the PSM turned about its base z by ``degrees`` from T_PSM from now on."""
        self.set(f"psm_yaw {degrees:g}")

    def last_hold(self) -> float:
        """When the robot side last received ``MTMR/hold`` (monotonic [s]; -inf if never): the arm's view."""
        return self.set("hold")

    def close(self) -> int:
        gaps = self.set("quit")
        self.process.wait(10.0)
        return int(gaps)


def _player_main(endpoint: str) -> None:
    names = tuple(j.name for j in load_mtm().joints)
    place_process("sim", Settings(connect=endpoint))  # the robot's stand-in: placed as the simulated dVRK is
    with open_session(connect=endpoint) as session:
        player = RobotPlayer(session, names)
        holds = [-math.inf]  # arrivals of MTMR/hold here, at the arm, as the simulated dVRK would see them
        hold_sub = declare_subscriber(
            session, ROBOT.mtm_hold, EMPTY, lambda r: holds.append(r.arrival_s), counters=MessageCounters(),
            direct=True,
        )  # fmt: skip
        print("ready", flush=True)
        for line in sys.stdin:
            command = line.strip()
            if command == "quit":
                hold_sub.close()
                player.close()
                print("gaps", player.gaps, flush=True)
                return
            if command == "hold":
                print("hold", holds[-1], flush=True)
                continue
            if command.startswith("gap "):  # the MTM stream stopped for this many milliseconds, then on again
                player.mode = "stop"
                time.sleep(float(command.split()[1]) / 1e3)
                player.mode = "good"
                print("gap", player.last_mtm_put_s, flush=True)
                continue
            if command.startswith("psm_yaw "):  # the PSM reported turned about its base z by this many degrees
                player.set_psm_yaw(math.radians(float(command.split()[1])))
                time.sleep(3 * PERIOD_S)
                print("psm_yaw", player.last_mtm_put_s, flush=True)
                continue
            previous = player.mode
            player.mode = command
            time.sleep(3 * PERIOD_S)  # the period that read the old mode has finished by now
            print(previous, player.last_mtm_put_s, flush=True)


@dataclass
class Rig:
    client: zenoh.Session
    player: PlayerProcess
    service: ServiceProcess
    states: Inbox[GuidanceState]
    views: Inbox[GuidanceState]
    efforts: Inbox[JointStateMsg]
    holds: Inbox[EmptyMsg]
    frees: Inbox[EmptyMsg]
    optimum_pub: object
    command_pub: object
    law: CartesianImpedance

    def publish_target(self, offset_m: np.ndarray | None, via: object | None = None) -> None:
        """z* at ``offset_m`` from the tool (None: an infeasible optimum), from the test's client or ``via``."""
        if offset_m is None:
            message = Optimum(stamp=time.time(), feasible=False, reason="test: no grasp")
        else:
            T = T_PSM.copy()
            T[:3, 3] += offset_m
            message = Optimum(
                stamp=time.time(), feasible=True, z_star=(0.1, 0.2), H=30.0,
                branch=Branch(jaw_flipped=False, roll_turns=0),
                T_psmbase_tip=Pose(position_m=tuple(T[:3, 3]), quaternion_xyzw=(0.0, 0.0, 0.0, 1.0)),
            )  # fmt: skip
        (via or self.optimum_pub).put(message)  # type: ignore[attr-defined]

    def command(self, message: Payload, name: str) -> None:
        self.command_pub[name].put(message)  # type: ignore[index]

    def engage(self) -> GuidanceState:
        """Target 10 mm away, MTM stream good, guidance enabled; returns a state with the full capped cue."""
        return self.engage_at(CAP_N)

    def engage_at(
        self, cap_N: float, offset_m: np.ndarray = TARGET_OFFSET_PSM_M, via: object | None = None
    ) -> GuidanceState:
        """As :meth:`engage`, with the force cap ``cap_N`` in force, z* at ``offset_m`` published ``via``."""
        self.player.set("good")
        self.publish_target(offset_m, via)
        distance_m = float(np.linalg.norm(offset_m)) / SCALE  # at the MTM, through the teleoperation scale

        def pulling(s: GuidanceState) -> bool:
            return (
                s.enabled
                and float(np.linalg.norm(s.wrench[:3])) > cap_N - 1e-6
                and abs((s.distance_m or 0.0) - distance_m) < 1e-6
            )

        deadline = time.monotonic() + START_TIMEOUT_S
        while time.monotonic() < deadline:
            before = len(self.states)
            self.command(GuidanceEnable(stamp=time.time(), enabled=True), "guidance_enable")
            try:
                _, state = self.states.wait_for(pulling, 2.0, after=before)
                return state
            except AssertionError:
                continue  # a scheduling hiccup tripped the watchdog: enable again
        raise AssertionError("guidance did not engage:\n" + self.service.log())


@pytest.fixture(scope="module")
def rig(endpoint: str, client: zenoh.Session, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Rig]:
    counters = MessageCounters()
    states: Inbox[GuidanceState] = Inbox()
    views: Inbox[GuidanceState] = Inbox()
    efforts: Inbox[JointStateMsg] = Inbox()
    holds: Inbox[EmptyMsg] = Inbox()
    frees: Inbox[EmptyMsg] = Inbox()
    subs: list[Any] = [
        declare_subscriber(client, APP.guidance_state, JsonCodec(GuidanceState), states, counters=counters),
        declare_subscriber(client, APP.guidance_view, JsonCodec(GuidanceState), views, counters=counters),
        declare_subscriber(client, ROBOT.mtm_servo_jf, JOINT_STATE, efforts, counters=counters),
        declare_subscriber(client, ROBOT.mtm_hold, EMPTY, holds, counters=counters),
        declare_subscriber(client, ROBOT.mtm_free, EMPTY, frees, counters=counters),
    ]
    player = PlayerProcess(endpoint)
    optimum_pub = declare_publisher(client, APP.optimiser_optimum, JsonCodec(Optimum), qos=EVENT)
    command_pub: dict[str, Any] = {
        name: declare_publisher(client, APP.command(name), CommandCodec(APP), qos=EVENT)
        for name in ("guidance_enable", "gains")
    }
    rates = {
        "NEEDLEGUIDE_STATE_RATE_HZ": str(STATE_RATE_HZ),
        "NEEDLEGUIDE_PSM_STATE_RATE_HZ": str(STATE_RATE_HZ),
        "NEEDLEGUIDE_GUIDANCE_RATE_HZ": str(GUIDANCE_RATE_HZ),
    }
    service = ServiceProcess("guidance", endpoint, tmp_path_factory.mktemp("guidance"), env=rates)
    law = CartesianImpedance(build_mtm_model(load_mtm()), gains=EPISODE_GAINS, q_rest_mtm=Q_MTM)
    rig = Rig(client, player, service, states, views, efforts, holds, frees, optimum_pub, command_pub, law)
    try:
        states.wait_for(lambda s: True, START_TIMEOUT_S)
        assert optimum_pub.wait_for_subscribers(EVENT_TIMEOUT_S)
        assert all(p.wait_for_subscribers(EVENT_TIMEOUT_S) for p in command_pub.values())
        yield rig
    finally:
        code = service.stop()
        gaps = player.close()
        print(f"\nrobot player: {gaps} MTM gaps longer than 3 periods")
        for pub in (optimum_pub, *command_pub.values()):
            pub.close()
        for sub in subs:
            sub.close()
        assert code == 0, service.log()
        assert counters.total_rejected() == 0


def _after(seq: int, periods: int) -> Callable[[GuidanceState], bool]:
    return lambda s: s.seq >= seq + periods


def _zero(state: GuidanceState) -> bool:
    return all(v == 0.0 for v in state.wrench)


# ------------------------------------------------------------------------------------------------- tests


def test_a_target_away_from_the_hand_gives_the_capped_cue_and_eq20_efforts(rig: Rig) -> None:
    rig.engage()
    before, efforts_before = len(rig.states), len(rig.efforts)
    rig.states.wait_for(lambda s: s.seq > 0, after=before + 200)  # 200 periods at the cap
    window = [s for _, s in rig.states.items[before:]]
    assert all(np.linalg.norm(s.wrench[:3]) <= CAP_N + 1e-9 for s in window)
    assert all(np.linalg.norm(s.wrench[3:]) <= EPISODE_SAFETY.torque_cap_Nm + 1e-9 for s in window)
    engaged = [s for s in window if s.enabled]
    assert engaged, "no engaged period in the window"
    wrench = np.asarray(engaged[-1].wrench)
    # The cue points from the hand to the eq. (18) target: +x of the PSM base through R_c.
    mapping = MasterSlaveMapping.latched(rig.law.kinematics.tip_pose(Q_MTM), T_PSM, SCALE)
    T_goal = mapping.mtm_from_psm(make_transform(np.eye(3), T_PSM[:3, 3] + TARGET_OFFSET_PSM_M))
    direction = T_goal[:3, 3] - rig.law.kinematics.tip_pose(Q_MTM)[:3, 3]
    np.testing.assert_allclose(wrench[:3], CAP_N * direction / np.linalg.norm(direction), atol=1e-6)
    assert engaged[-1].distance_m == pytest.approx(0.05, rel=1e-6)
    # The efforts are eq. (20) with that wrench, as computed here in-process.
    expected = rig.law.joint_efforts(Q_MTM, np.zeros(7), T_goal, wrench_guidance_world=wrench).efforts_mtm_Nm
    assert expected is not None
    # The arm holds still, so every engaged period commands the same efforts; a period the loaded machine
    # lost to an input gap sends compensation only. Some effort message must be eq. (20) exactly.
    _, effort_msg = rig.efforts.wait_for(
        lambda m: bool(np.allclose(m.effort, expected, atol=1e-6)), after=max(0, efforts_before - 50)
    )
    assert effort_msg.name == tuple(j.name for j in load_mtm().joints)


def test_a_re_latch_keeps_the_registration_when_the_psm_does_not_hold_its_orientation(rig: Rig) -> None:
    """Re-enabling latches eq. (18) again where the arms are, but only the offset: the rotation R_c between
    the bases stays the one learned at the first coupling. A PSM reported 40 deg off the orientation the MTM
    commands (a wrist at its limit, a lagging tool) must not turn the target: the cue would pull the hand to
    a pose that does not command z*."""
    first = rig.engage()
    assert first.orientation_error_rad == pytest.approx(0.0, abs=1e-6)
    assert first.distance_m == pytest.approx(0.05, rel=1e-6)
    couplings = _config(rig)["couplings"]
    assert isinstance(couplings, int) and couplings >= 1
    rig.player.psm_yaw(40.0)
    try:
        rig.engage()  # guidance_enable again: coupled anew with the turned PSM
        # The state engage() returns may come from a period before the enable was taken: the coupling count
        # (one round trip per query) says when the re-latch has happened.
        assert _config_when(rig, lambda c: c["couplings"] != couplings)["couplings"] > couplings
        before = len(rig.states)
        _, later = rig.states.wait_for(lambda s: s.enabled and s.orientation_error_rad is not None, after=before)
        assert later.orientation_error_rad == pytest.approx(0.0, abs=1e-6)
        assert later.distance_m == pytest.approx(0.05, rel=1e-6)
        assert "40.0 deg from the orientation the MTM commands" in rig.service.log()
    finally:
        rig.player.psm_yaw(0.0)


def test_the_state_carries_its_loop_timing(rig: Rig) -> None:
    """Rates and latencies are benchmark figures (``needleguide bench bus``); here the stream must count
    its periods, arrive in order and carry consistent timing stats."""
    rig.engage()
    before = len(rig.states)
    t0, first = rig.states.wait_for(lambda s: True, after=before)
    t1, last = rig.states.wait_for(_after(first.seq, 1000), timeout_s=10.0, after=before)
    window = [s for _, s in rig.states.items[before:] if first.seq <= s.seq <= last.seq]
    rate = (last.seq - first.seq) / (t1 - t0)
    lost = (last.seq - first.seq + 1) - len(window)
    latencies = np.array([s.stats.latency_s for s in window if s.stats and s.stats.latency_s is not None])
    compute = np.array([s.stats.compute_s for s in window if s.stats])
    assert first.stats is not None and last.stats is not None
    misses = last.stats.deadline_misses - first.stats.deadline_misses
    print(
        f"\nstate rate {rate:.0f} Hz, lost {lost}; MTM arrival -> effort publish "
        f"p50 {1e3 * np.median(latencies):.2f} ms, "
        f"p99 {1e3 * np.quantile(latencies, 0.99):.2f} ms, max {1e3 * latencies.max():.2f} ms; compute p50 "
        f"{1e6 * np.median(compute):.0f} us p99 {1e6 * np.quantile(compute, 0.99):.0f} us; deadline misses {misses} "
        f"of {last.seq - first.seq}; engaged periods {len(latencies)}"
    )
    seqs = [s.seq for s in window]
    assert seqs == sorted(set(seqs)), "guidance states out of order or repeated"
    assert len(latencies) > 0 and np.all(latencies >= 0.0)
    assert np.all(compute > 0.0)
    assert misses >= 0 and last.stats.loops > first.stats.loops


def _watchdog(state: GuidanceState) -> bool:
    return state.fault_kind == FaultKind.WATCHDOG


def _latched(state: GuidanceState) -> bool:
    return state.fault_kind is not None and FaultKind(state.fault_kind).latched


ATTEMPTS = 8  # a loaded machine may trip the watchdog on its own before the test's action; then retry


def _shown(state: GuidanceState) -> tuple[bool, str | None, str]:
    return state.enabled, state.fault_kind, state.status


def test_displays_get_every_twentieth_state_and_each_change_at_once(rig: Rig) -> None:
    """``guidance/view`` carries the state at 50 Hz (every 20th period of the 1 kHz loop) for the dashboard
    and the front door, and any state whose enabled, fault kind or status differs from the last shown."""
    rig.engage()
    s0, v0 = len(rig.states), len(rig.views)
    rig.states.wait_for(lambda s: True, after=s0 + 400)
    states = {s.seq: s for _, s in rig.states.items[s0:]}
    views = [v for _, v in rig.views.items[v0:] if v.seq in states]
    assert views and all(v == states[v.seq] for v in views)  # the same message, not a summary
    due = {k for k in states if k % 20 == 0}
    assert len(due & {v.seq for v in views}) >= 0.9 * len(due)  # STATE QoS may drop under congestion
    for before, view in itertools.pairwise(views):
        if view.seq % 20 != 0:
            assert _shown(view) != _shown(before), (before, view)
    assert len(views) < len(states) / 5  # a display rate, not the loop's


def test_a_stopped_mtm_stream_zeroes_the_cue_within_3_periods_latches_beyond_30_ms_and_only_re_enable_resumes(
    rig: Rig,
) -> None:
    for _ in range(ATTEMPTS):
        rig.engage()
        holds_before, states_before = len(rig.holds), len(rig.states)
        t_last = rig.player.set("stop")
        rig.holds.wait_for(lambda m: True, after=holds_before)
        t_zero, zero = rig.states.wait_for(lambda s: not s.enabled and _zero(s), after=states_before)
        t_fault, faulted = rig.states.wait_for(lambda s: _watchdog(s) and _zero(s), after=states_before)
        t_hold = rig.player.last_hold()  # the hold as the arm received it (this process decodes 2 kHz)
        if t_hold > t_last and zero.fault_kind == FaultKind.DROPOUT:  # not a trip of its own before the stop
            break
        rig.player.set("good")
    else:
        raise AssertionError("the watchdog kept tripping before the stream was stopped")
    zero_s, trip_s, hold_s = t_zero - t_last, t_fault - t_last, t_hold - t_last
    print(
        f"\nwatchdog: last MTM sample -> zero-cue state {1e3 * zero_s:.1f} ms, -> latched state {1e3 * trip_s:.1f} "
        f"ms, -> hold at the arm {1e3 * hold_s:.1f} ms"
    )
    assert zero_s < 3 * PERIOD_S + WATCHDOG_SLACK_S  # the cue is zero within 3 periods, as a dropout first
    assert hold_s > DVRK_HARDWARE_WATCHDOG_S and hold_s < DVRK_HARDWARE_WATCHDOG_S + WATCHDOG_SLACK_S
    assert not faulted.enabled and faulted.status == "stale_input"
    assert faulted.latched_faults == zero.latched_faults + 1 and faulted.dropouts == zero.dropouts
    rig.views.wait_for(lambda v: v.seq == faulted.seq)  # the displays get the trip at once, not at their rate
    # No more efforts once latched; fresh data alone does not resume.
    efforts_at_fault = len(rig.efforts)
    rig.player.set("good")
    resumed = len(rig.states)
    _, later = rig.states.wait_for(_after(faulted.seq, 300), after=resumed)
    assert _watchdog(later) and _zero(later) and not later.enabled
    assert all(_zero(s) for _, s in rig.states.items[resumed:])
    assert len(rig.efforts) - efforts_at_fault <= 1  # at most one effort message was already in flight
    # An explicit re-enable does, and tells the arm to let go.
    frees_before = len(rig.frees)
    rig.engage()
    rig.frees.wait_for(lambda m: True, after=frees_before)


def test_a_short_gap_is_a_dropout_that_latches_nothing_and_the_cue_ramps_back_by_itself(rig: Rig) -> None:
    """A gap of 4 MTM periods (20 ms, under the arm's own 30 ms watchdog): zero cue, then the cue again with no
    enable, ramped in from zero at the force rate limit."""
    step_N = EPISODE_SAFETY.force_rate_N_per_s / GUIDANCE_RATE_HZ  # the first period after a reset
    for _ in range(ATTEMPTS):
        engaged = rig.engage()
        before = len(rig.states)
        rig.player.set("gap 20")
        try:
            _, gap = rig.states.wait_for(lambda s: s.fault_kind is not None, after=before)
            _, back = rig.states.wait_for(lambda s, seq=gap.seq: s.enabled and s.seq > seq, after=before)
        except AssertionError:
            continue
        if gap.fault_kind == FaultKind.DROPOUT and back.latched_faults == engaged.latched_faults:
            break  # else the loaded machine stretched the gap beyond 30 ms: try again
    else:
        raise AssertionError("every short gap latched")
    assert _zero(gap) and not gap.enabled and gap.fault is not None
    assert back.dropouts == engaged.dropouts + 1
    assert float(np.linalg.norm(back.wrench[:3])) <= step_N + 1e-9  # ramped, not the 3 N at once
    _, pulling = rig.states.wait_for(lambda s: float(np.linalg.norm(s.wrench[:3])) > CAP_N - 1e-6, after=before)
    assert pulling.latched_faults == engaged.latched_faults


def test_nan_mtm_state_is_refused_counted_and_latched(rig: Rig) -> None:
    state = rig.engage()
    assert state.stats is not None
    rejected_before = state.stats.rejected
    before = len(rig.states)
    rig.player.set("nan")
    _, faulted = rig.states.wait_for(_latched, after=before)
    assert _zero(faulted) and faulted.fault_kind in (FaultKind.NAN_INPUT, FaultKind.WATCHDOG)
    _, later = rig.states.wait_for(_after(faulted.seq, 1000), after=before)  # 1 s of loop periods
    # About STATE_RATE_HZ NaN samples arrive in that second; each is refused and counted.
    assert later.stats is not None and later.stats.rejected >= rejected_before + STATE_RATE_HZ / 4
    assert _zero(later) and _latched(later) and later.latched_faults == faulted.latched_faults
    assert any(s.fault_kind == FaultKind.NAN_INPUT for _, s in rig.states.items[before:])
    rig.engage()


def _no_target_or_trip(state: GuidanceState) -> bool:
    return _latched(state) or state.fault_kind == FaultKind.NO_TARGET


def test_an_infeasible_optimum_gives_zero_force(rig: Rig) -> None:
    for _ in range(ATTEMPTS):
        rig.engage()
        before = len(rig.states)
        rig.publish_target(None)
        _, state = rig.states.wait_for(_no_target_or_trip, after=before)
        if not _latched(state):
            break
    else:
        raise AssertionError("the watchdog kept tripping")
    assert _zero(state) and state.distance_m is None and state.fault is not None and "test: no grasp" in state.fault
    efforts_before = len(rig.efforts)
    _, still = rig.states.wait_for(_after(state.seq, 100), after=before)
    assert _zero(still)
    if not _latched(still):
        rig.efforts.wait_for(lambda m: True, after=efforts_before)  # the free master is still compensated
    rig.engage()


def test_an_optimiser_that_vanishes_latches_a_fault_at_once(rig: Rig, endpoint: str) -> None:
    """A killed optimiser's liveliness token goes with its session: the guidance latches then, not 3 s later
    when the last optimum turns stale (a quick restart would hide the death), and pulls again once enabled
    with an optimum."""
    with open_session(connect=endpoint) as optimiser:
        # Its optimum comes over its own session, as a real optimiser's does: one that the test's client sent
        # could still be on its way when the token goes, and would set a target after the drop.
        pub = declare_publisher(optimiser, APP.optimiser_optimum, JsonCodec(Optimum), qos=EVENT)
        assert pub.wait_for_subscribers(EVENT_TIMEOUT_S)
        token = declare_alive(optimiser, APP, "optimiser")
        for _ in range(ATTEMPTS):
            rig.engage_at(CAP_N, offset_m=np.array([0.012, 0.0, 0.0]), via=pub)  # 60 mm at the MTM: this optimum
            before = len(rig.states)
            t_gone = time.time()
            token.undeclare()
            _, state = rig.states.wait_for(_latched, after=before)
            if not _watchdog(state):
                break
            token = declare_alive(optimiser, APP, "optimiser")
        else:
            raise AssertionError("the watchdog kept tripping")
        pub.close()
    assert state.fault_kind == FaultKind.OPTIMISER_GONE and state.fault is not None, state.fault
    assert _zero(state) and state.stamp - t_gone < 1.0  # the optimum itself is 3 s from stale by its age
    assert "optimiser gone" in rig.service.log()
    rig.engage()  # a new optimum is a target again


def _config(rig: Rig) -> dict[str, object]:
    return dict(get_config(rig.client, APP, "guidance", timeout_s=EVENT_TIMEOUT_S).values)


def _config_when(rig: Rig, done: Callable[[dict[str, object]], bool]) -> dict[str, object]:
    """The service's config once ``done`` holds for it, or the last one read after EVENT_TIMEOUT_S; each query
    is a round trip to the service: an event, not a sleep."""
    deadline = time.monotonic() + EVENT_TIMEOUT_S
    config = _config(rig)
    while not done(config) and time.monotonic() < deadline:
        config = _config(rig)
    return config


def _softer_in_force(config: dict[str, object]) -> bool:
    return config["stiffness"] == [50.0, 50.0, 50.0, 1.0, 1.0, 1.0]


def test_an_unstable_gain_is_refused_and_the_gains_stay(rig: Rig) -> None:
    assert wait_for_queryable(rig.client, APP.config_get("guidance"), EVENT_TIMEOUT_S)
    before = _config(rig)
    unstable = Gains(
        stamp=time.time(), mass=(0.01,) * 6, stiffness=(10.0, 10.0, 10.0, 0.1, 0.1, 0.1), damping=(50.0,) * 6
    )
    rig.command(unstable, "gains")
    after = _config_when(rig, lambda c: c["gains_refused"] != before["gains_refused"])
    assert after["gains_refused"] == int(before["gains_refused"]) + 1  # type: ignore[call-overload]
    assert "unstable" in str(after["last_gains_refusal"])
    assert after["stiffness"] == before["stiffness"] and after["damping"] == before["damping"]
    # A stable set is taken.
    softer = Gains(
        stamp=time.time(), mass=tuple(EPISODE_GAINS.mass), stiffness=(50.0, 50.0, 50.0, 1.0, 1.0, 1.0),
        damping=tuple(EPISODE_GAINS.damping),
    )  # fmt: skip
    rig.command(softer, "gains")
    assert _config_when(rig, _softer_in_force)["stiffness"] == [50.0, 50.0, 50.0, 1.0, 1.0, 1.0]


def test_the_caps_are_set_on_the_bus_checked_against_the_gains_and_hold(rig: Rig) -> None:
    softer = Gains(
        stamp=time.time(), mass=tuple(EPISODE_GAINS.mass), stiffness=(50.0, 50.0, 50.0, 1.0, 1.0, 1.0),
        damping=tuple(EPISODE_GAINS.damping),
    )  # fmt: skip
    rig.command(softer, "gains")  # K_p 50 N/m at the 30 mm working error: 1.5 N of spring
    _config_when(rig, _softer_in_force)
    for bad, reason in (
        ({"force_cap_N": 1.0}, "do not fit those caps"),
        ({"force_cap_N": 0.0}, "must be in"),
        ({"force_cap_N": 11.0}, "must be in"),
        ({"torque_cap_Nm": "lots"}, "finite number"),
        ({"teleoperation_scale": 1.5}, "must be in"),
        ({"max_input_age_s": 1.0}, "cannot set"),
    ):
        with pytest.raises(RemoteError, match=reason):
            set_config(rig.client, APP, "guidance", bad, timeout_s=EVENT_TIMEOUT_S)  # type: ignore[arg-type]
    assert _config(rig)["force_cap_N"] == CAP_N
    try:
        set_config(rig.client, APP, "guidance", {"force_cap_N": 1.5}, timeout_s=EVENT_TIMEOUT_S)
        assert _config(rig)["force_cap_N"] == 1.5
        rig.engage_at(1.5)
        before = len(rig.states)
        rig.states.wait_for(lambda s: s.seq > 0, after=before + 100)
        window = [s for _, s in rig.states.items[before:] if s.enabled]
        assert window and all(np.linalg.norm(s.wrench[:3]) <= 1.5 + 1e-9 for s in window)
        assert all(s.force_cap_N == 1.5 for s in window)
    finally:
        set_config(rig.client, APP, "guidance", {"force_cap_N": CAP_N}, timeout_s=EVENT_TIMEOUT_S)


if __name__ == "__main__":  # the robot player process (PlayerProcess)
    _player_main(sys.argv[1])
