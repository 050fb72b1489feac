"""Bad input on the bus: garbage on every documented key while a guided grasp runs; the grasp completes.

Every key of :mod:`app.bus.keys` (the CRTK keys of both arms and the needle, every ``needleguide/`` key and
command) gets, round-robin, each kind of garbage :func:`garbage_for` makes: random bytes, a valid message of
its own type truncated, oversized, carrying NaN/infinity, and a valid message of another type; every
service's ``config/<service>/set`` gets garbage queries. Meanwhile the headless client drives a whole grasp
(:func:`guided_grasp`). Checks: the grasp is accepted and its stitch outcome published, no service
restarted, the subscribers counted what they refused, and no service logged a traceback.
"""

from __future__ import annotations

import dataclasses
import json
import random
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from app.bus.cdr import JOINT_STATE, OPERATING_STATE, POSE_STAMPED, STRING_STAMPED, WRENCH_STAMPED, typestore
from app.bus.codec import DEFAULT_CDR_MAX_BYTES, DEFAULT_JSON_MAX_BYTES
from app.bus.errors import BusTimeout
from app.bus.keys import ROBOT_KEY_TABLE, AppKeys
from app.bus.messages import JointStateMsg, OperatingStateMsg, PoseMsg, Stamp, StringStampedMsg, WrenchMsg
from app.bus.schemas import (
    AcceptGrasp,
    GraspTaken,
    JsonCodec,
    StitchOutcome,
)
from app.campaign.results import ItemResult
from app.campaign.rig import EVENT_TIMEOUT_S, Rig, RigOptions, open_rig

__all__ = ["GARBAGE_KINDS", "garbage_during_grasp", "garbage_for", "guided_grasp"]

GARBAGE_KINDS = ("random", "truncated", "oversized", "nan", "wrong_type")
SEND_EVERY_S = 0.002  # one garbage message every 2 ms over all keys (~500 per second)


def _cdr_sample(ros_type: str) -> bytes:
    stamp = Stamp.now()
    if ros_type.endswith("JointState"):
        names = tuple(f"j{i}" for i in range(7))
        return JOINT_STATE.encode(JointStateMsg(stamp=stamp, name=names, position=np.zeros(7), velocity=np.zeros(7)))
    if ros_type.endswith("PoseStamped"):
        return POSE_STAMPED.encode(PoseMsg(stamp=stamp, position=np.zeros(3), quaternion_xyzw=np.array([0, 0, 0, 1.0])))
    if ros_type.endswith("WrenchStamped"):
        return WRENCH_STAMPED.encode(WrenchMsg.from_vector(np.zeros(6), stamp=stamp))
    if ros_type.endswith("OperatingState"):
        return OPERATING_STATE.encode(OperatingStateMsg(stamp=stamp, state="ENABLED", is_homed=True))
    if ros_type.endswith("StringStamped"):
        return STRING_STAMPED.encode(StringStampedMsg(stamp=stamp, string="enable"))
    return b"\x00\x01\x00\x00\x00"  # std_msgs/Empty


def _cdr_nan(ros_type: str) -> bytes:
    """A message of ``ros_type`` with NaN and infinity where it has numbers (rosbags serialises what our
    message classes refuse to build); for types without numbers, a NaN JointState."""
    store = typestore()
    t = store.types
    header = t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=1, nanosec=0), frame_id="")
    if ros_type.endswith("PoseStamped"):
        point = t["geometry_msgs/msg/Point"](x=float("nan"), y=0.0, z=float("inf"))
        quat = t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=float("nan"))
        msg = t["geometry_msgs/msg/PoseStamped"](
            header=header, pose=t["geometry_msgs/msg/Pose"](position=point, orientation=quat)
        )
        return bytes(store.serialize_cdr(msg, "geometry_msgs/msg/PoseStamped"))
    if ros_type.endswith("WrenchStamped"):
        v = t["geometry_msgs/msg/Vector3"](x=float("nan"), y=float("inf"), z=0.0)
        msg = t["geometry_msgs/msg/WrenchStamped"](
            header=header, wrench=t["geometry_msgs/msg/Wrench"](force=v, torque=v)
        )
        return bytes(store.serialize_cdr(msg, "geometry_msgs/msg/WrenchStamped"))
    nan = np.array([np.nan, np.inf, -np.inf, 0, 0, 0, 0])
    msg = t["sensor_msgs/msg/JointState"](
        header=header, name=[f"j{i}" for i in range(7)], position=nan, velocity=nan, effort=nan
    )
    return bytes(store.serialize_cdr(msg, "sensor_msgs/msg/JointState"))


def _json_sample(name: str) -> bytes:
    payload: dict[str, Any] = {"v": 1, "stamp": time.time()}
    if name == "guidance_state":
        payload.update(
            seq=1, enabled=True, fault=None, wrench=[0.0] * 6, distance_m=0.0, force_cap_N=3.0, torque_cap_Nm=0.1
        )
    return json.dumps(payload).encode()


def garbage_for(key_name: str, kind: str, rng: random.Random, *, robot: bool, ros_type: str = "") -> bytes:
    """One garbage payload of ``kind`` for the key named ``key_name`` (a ROBOT_KEY_TABLE or AppKeys.all name)."""
    if kind == "random":
        return bytes([0xFF]) + rng.randbytes(rng.randint(0, 600))  # 0xFF: neither a CDR header nor JSON
    if kind == "truncated":
        full = _cdr_sample(ros_type) if robot else _json_sample(key_name)
        return full[: rng.randint(0, max(0, len(full) - 1))]
    if kind == "oversized":
        limit = DEFAULT_CDR_MAX_BYTES if robot else DEFAULT_JSON_MAX_BYTES
        return (b"\x00\x01\x00\x00" if robot else b'{"v":1,"pad":"') + bytes(limit + 1)
    if kind == "nan":
        if robot:
            return _cdr_nan(ros_type)
        return b'{"v": 1, "stamp": NaN, "enabled": true, "z": [Infinity, -Infinity], "wrench": [NaN, 0, 0, 0, 0, 0]}'
    if kind == "wrong_type":
        if robot:  # another type's valid sample
            other = "geometry_msgs/msg/WrenchStamped" if "Wrench" not in ros_type else "sensor_msgs/msg/JointState"
            return _cdr_sample(other)
        other = "command_reset" if key_name in ("guidance_state", "guidance_view") else "guidance_state"
        return _json_sample(other) if other == "guidance_state" else b'{"v": 1, "stamp": 1.0, "name": "x", "seq": "1"}'
    raise ValueError(f"unknown garbage kind {kind!r}; one of {GARBAGE_KINDS}")


class GarbagePublisher:
    """Publishes garbage on every documented key from a thread until stopped; counts what it sent."""

    def __init__(self, rig: Rig, seed: int = 6) -> None:
        self.rig = rig
        self.rng = random.Random(seed)
        self.sent: dict[str, int] = {}
        self.queries = 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, name="garbage", daemon=True)

    def _targets(self) -> list[tuple[str, str, bool, str]]:
        robot = self.rig.keys.robot
        app: AppKeys = self.rig.keys.app
        out = [(e.name, robot.key_of(e), True, e.ros_type) for e in ROBOT_KEY_TABLE]
        out += [(name, key, False, "") for name, key in app.all().items()]
        return out

    def _run(self) -> None:
        session = self.rig.system.session
        targets = self._targets()
        publishers = {key: session.declare_publisher(key) for _, key, _, _ in targets}
        services = ("sim", "optimiser", "guidance", "grasp")
        k = 0
        try:
            while not self.stop.wait(SEND_EVERY_S):
                name, key, robot, ros_type = targets[k % len(targets)]
                kind = GARBAGE_KINDS[(k // len(targets)) % len(GARBAGE_KINDS)]
                publishers[key].put(garbage_for(name, kind, self.rng, robot=robot, ros_type=ros_type))
                self.sent[kind] = self.sent.get(kind, 0) + 1
                if k % 200 == 0:  # a garbage config query now and then
                    service = services[(k // 200) % len(services)]
                    payload = garbage_for("config", GARBAGE_KINDS[(k // 200) % 4], self.rng, robot=False)
                    for _ in session.get(self.rig.keys.app.config_set(service), payload=payload, timeout=0.5):
                        pass
                    self.queries += 1
                k += 1
        finally:
            for pub in publishers.values():
                pub.undeclare()

    def __enter__(self) -> GarbagePublisher:
        self.thread.start()
        return self

    def __exit__(self, *_: object) -> None:
        self.stop.set()
        self.thread.join(10.0)


ACCEPT_TRIES = 3  # as an operator would: a refused grasp, then the reach again under guidance


def _settled(rig: Rig, states: Any, start: float, timeout_s: float, settle_mm: float) -> list[float]:
    """Follow the guidance until the MTM settled (within ``settle_mm`` of the target, or still), re-enabling
    after a watchdog trip as an operator would; the distances seen."""
    from app.bus.schemas import GuidanceEnable

    distances: list[float] = []
    index = len(states)
    began = time.monotonic()
    while time.monotonic() - start < timeout_s:
        index, _, state = states.wait_for(lambda _s: True, EVENT_TIMEOUT_S, after=index)
        index += 1
        if not state.enabled:
            if index % 200 == 0:
                rig.system.publish(
                    rig.keys.app.command("guidance_enable"),
                    JsonCodec(GuidanceEnable),
                    GuidanceEnable(stamp=time.time(), enabled=True),
                )
            continue
        if state.distance_m is None:
            continue
        distances.append(state.distance_m)
        stopped = len(distances) > 1000 and max(distances[-500:]) - min(distances[-500:]) < 1e-4
        if time.monotonic() - began > 3.0 and (state.distance_m < settle_mm * 1e-3 or stopped):
            break
        index = len(states)  # skip to the newest: the loop only needs to follow, not to read every state
    return distances


def guided_grasp(rig: Rig, *, timeout_s: float = 120.0, settle_mm: float = 3.0) -> dict[str, Any]:
    """A whole guided grasp with typed messages only: guidance on, the hand reaching for a grasp off z*, the
    pull, ``accept_grasp`` once the MTM settled (re-enabling after a watchdog trip, as an operator would;
    up to :data:`ACCEPT_TRIES` reaches when refused), and the stitch outcome. Returns what was taken (the
    last try) and the outcome (None when refused)."""

    states = rig.guidance_states()
    optimum = rig.guided_reach()
    start = time.monotonic()
    distances: list[float] = []
    app = rig.keys.app
    for attempt in range(ACCEPT_TRIES):
        if attempt > 0:  # refused: guidance on again and the hand reaching for z* itself, as the cue told it
            rig.guided_reach(offset=(0.0, 0.0))
        distances += _settled(rig, states, start, timeout_s, settle_mm)
        with rig.system.expect(app.grasp_taken, JsonCodec(GraspTaken)) as taken_exp:
            taken = rig.system.command_until(
                app.command("accept_grasp"),
                JsonCodec(AcceptGrasp),
                lambda: AcceptGrasp(stamp=time.time()),
                taken_exp,
                timeout_s=30.0,
            )
        if taken.accepted:
            break
    outcome = None
    if taken.accepted:
        outcome = rig.system.wait_for(app.stitch_outcome, JsonCodec(StitchOutcome), timeout_s=timeout_s)
    return {
        "z_star": optimum.z_star,
        "taken": taken.model_dump(mode="json"),
        "outcome": None if outcome is None else outcome.model_dump(mode="json"),
        "distance_end_m": distances[-1] if distances else None,
        "seconds": round(time.monotonic() - start, 2),
        "accept_tries": attempt + 1,
    }


def _rejected_counts(rig: Rig) -> dict[str, Any]:
    from app.bus.session import get_config

    out: dict[str, Any] = {}
    for service, field in (("sim", "rejected_messages"),):
        try:
            out[service] = get_config(rig.system.session, rig.keys.app, service, timeout_s=10.0).values.get(field)  # type: ignore[arg-type]
        except (BusTimeout, Exception):
            out[service] = None
    last = rig.guidance_states().last()
    out["guidance"] = last[1].stats.rejected if last is not None and last[1].stats is not None else None
    return out


def garbage_during_grasp(options: RigOptions | None = None, *, log_dir: Path | None = None) -> ItemResult:
    """Garbage on every documented key (and garbage config queries) while :func:`guided_grasp` runs.

    The watchdog limit is 20 periods, as in the end-to-end test (a loaded machine trips 3 ms on its own)."""
    base = options or RigOptions(stale_periods=20)
    opts = dataclasses.replace(base)
    result = ItemResult("bad_input_garbage_on_every_key")
    with open_rig(opts, log_dir=log_dir) as rig:
        rig.guidance_states()
        rig.optimum()
        before = _rejected_counts(rig)
        pids = rig.pids()
        with GarbagePublisher(rig) as garbage:
            try:
                grasp = guided_grasp(rig)
            except BusTimeout as exc:
                grasp = {"error": str(exc)}
        after = _rejected_counts(rig)
        result.figures["garbage_sent_by_kind"] = dict(garbage.sent)
        result.figures["garbage_config_queries"] = garbage.queries
        result.figures["keys"] = len(garbage._targets())
        result.figures["rejected_before_after"] = {k: [before.get(k), after.get(k)] for k in after}
        result.figures["grasp"] = grasp
        taken = grasp.get("taken") or {}
        outcome = grasp.get("outcome") or {}
        result.check("grasp_accepted", bool(taken.get("accepted")))
        result.check("stitch_outcome_published", bool(outcome))
        result.check("no_service_restarted", rig.pids() == pids and not any(rig.restarts(n) for n in pids))
        counted = all(
            before.get(k) is not None and after.get(k) is not None and after[k] > before[k] for k in ("sim", "guidance")
        )
        result.check("rejections_counted", counted)
        tracebacks = {name: rig.log_text(name).count("Traceback") for name in pids}
        result.figures["tracebacks_logged"] = tracebacks
        result.check("no_traceback_logged", not any(tracebacks.values()))
    return result
