"""``needleguide bench bus``: the guidance loop's timing on the running system, measured on the bus.

Starts the system headless-driven but complete (simulated dVRK at 1 kHz, optimiser, guidance and, unless
``ui=False``, the 3D dashboard with ``viewers`` connected websocket viewers and the API front door), switches
guidance on, sends the simulated hand to a grasp, keeps the optimiser busy with needle nudges, and for
``duration_s`` records every ``needleguide/guidance/state`` and every ``MTMR/measured_js``. Figures:

- latency from the MTM state's publication (its header stamp) to the command computed from it (the
  guidance state's stamp, taken as the command goes out), p50/p99/p99.9/max;
- the same inside the guidance process (sample arrival to command publish);
- the missed-deadline fraction of the guidance loop (its own count); the guidance's ``dropouts`` (short
  input gaps, no latch) and ``latched_faults`` over the recording (each latched fault cleared with one
  ``guidance_enable`` within 100 ms, as an operator would, pressed again only if the fault still shows
  0.5 s later; counted as ``re_enables``); the fraction of
  states in which guidance was engaged, overall and while enabled (``engaged_fraction_while_enabled``);
- messages lost: gaps in the guidance states' sequence numbers as received here;
- the simulator's side: gaps between consecutive MTM state stamps (what the watchdog sees when the
  driver falls behind), its late periods and dropped physics steps;
- CPU used by each service process (and the router's) and each 1 kHz service's CPU placement;
- the machine: CPU model and family (``/proc/cpuinfo``), CPU count, load average before and after.

All figures come from one run; the machine is shared, so read them as what this machine did then.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import os
import struct
import sys
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from app.bus.cdr import CDR_LE_HEADER
from app.bus.codec import DEFAULT_CDR_MAX_BYTES
from app.bus.errors import MessageRejected
from app.bus.keys import ServiceName
from app.bus.schemas import GuidanceEnable, GuidanceState, JsonCodec, NeedleNudge, Optimum, SimHand
from app.control.guidance_machine import FaultKind
from app.errors import NeedleGuideError
from app.services.harness import HeadlessSystem
from app.services.launcher import Launcher
from app.services.router import router_process
from app.services.settings import Settings

__all__ = ["BUS_TARGETS", "run_bus_benchmark"]

BUS_TARGETS = {"latency_p99_s": 2e-3, "latency_p999_s": 5e-3, "missed_deadline_fraction": 1e-3, "messages_lost": 0}
HEADLESS = ("sim", "optimiser", "guidance")
UI = ("dashboard", "api")
NUDGE_EVERY_S = 0.1  # keeps the optimiser re-solving: a 0.5 mm needle nudge every 100 ms
NUDGE_M = 5e-4
CLOCK_TICKS = os.sysconf("SC_CLK_TCK")
REPRESS_AFTER_S = 0.5  # [s] a latched fault still shown this long after the enable: press again (refused while stale)
CONFIG_TIMEOUT_S = 10.0
START_TIMEOUT_S = 180.0  # the front door's imports alone take a minute on a busy 2-core machine


@dataclass(frozen=True)
class _HeaderStamp:
    """Reads only the header stamp of a little-endian CDR message [s]: the bench watches the 1 kHz MTM stream
    without paying for a full decode in the process that also hosts the router."""

    type_name: str = "std_msgs/msg/Header (stamp only)"
    max_bytes: int = DEFAULT_CDR_MAX_BYTES
    encoding: str = "application/cdr"

    def encode(self, message: float) -> bytes:
        raise NotImplementedError("the bench only reads stamps")

    def decode(self, payload: bytes, *, key: str) -> float:
        if len(payload) < 12 or payload[:2] != CDR_LE_HEADER[:2]:
            raise MessageRejected(key, "not a little-endian CDR message with a header")
        sec, nanosec = _STAMP.unpack_from(payload, 4)
        return sec + nanosec * 1e-9


_STAMP = struct.Struct("<iI")


@dataclass
class _Collector:
    """Keeps (arrival wall time, message) of one key while ``recording``; called on a zenoh thread."""

    items: list[tuple[float, Any]] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)
    recording: bool = False

    def __call__(self, received: Any) -> None:
        if self.recording:
            with self.lock:
                self.items.append((time.time(), received.message))

    def newest(self) -> Any:
        with self.lock:
            return self.items[-1][1] if self.items else None

    def taken(self) -> list[tuple[float, Any]]:
        with self.lock:
            return list(self.items)


def _latched(state: GuidanceState) -> bool:
    return state.fault_kind is not None and FaultKind(state.fault_kind).latched


@dataclass
class _Operator:
    """Presses "Guidance on" once per latched fault, and again only if it has not cleared a while later: the
    newest state the bench holds may lag behind the guidance, and every enable also re-latches eq. (18)."""

    pressed_for: int = -1  # the latched_faults count of the fault last pressed for
    pressed_s: float = -math.inf

    def presses_enable(self, newest: GuidanceState | None, now_s: float) -> bool:
        if newest is None or not _latched(newest):
            return False
        if newest.latched_faults == self.pressed_for and now_s - self.pressed_s < REPRESS_AFTER_S:
            return False
        self.pressed_for, self.pressed_s = newest.latched_faults, now_s
        return True


def _percentiles(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"p50": None, "p99": None, "p999": None, "max": None, "count": 0}
    arr = np.asarray(values)
    return {
        "p50": float(np.quantile(arr, 0.5)),
        "p99": float(np.quantile(arr, 0.99)),
        "p999": float(np.quantile(arr, 0.999)),
        "max": float(arr.max()),
        "count": len(values),
    }


def machine_kind() -> dict[str, Any]:
    """CPU model name and family of this machine (``/proc/cpuinfo``'s first processor) and its CPU count."""
    fields: dict[str, str] = {}
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if not line.strip():
                break  # the first processor's block is enough
            name, _, value = line.partition(":")
            fields.setdefault(name.strip(), value.strip())
    family = fields.get("cpu family")
    return {
        "cpu_model": fields.get("model name"),
        "cpu_family": int(family) if family and family.isdigit() else family,
        "cpus": os.cpu_count(),
    }


def _cpu_seconds(pid: int) -> float | None:
    """User + system CPU time [s] of a process (all its threads), from /proc; None if it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS


@contextlib.contextmanager
def _stdout_to_stderr() -> Iterator[None]:
    """Child processes inherit stdout; viser prints a banner there. Keep stdout for the JSON figures."""
    sys.stdout.flush()
    saved = os.dup(1)
    os.dup2(2, 1)
    try:
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def _drain(ws: Any) -> None:
    try:
        for _ in ws:
            pass
    except Exception:  # closed at the end of the run (or by the server): the viewer is done
        return


def _connect_viewers(port: int, count: int, log: Callable[[str], None], *, secret: str | None) -> list[Any]:
    """``count`` websocket viewers on the dashboard (as the front door's proxy connects a browser: with the
    run's ``secret``), each draining what viser sends."""
    import msgspec.msgpack
    import viser
    from websockets.sync.client import connect

    from app.dashboard.roles import SECRET_HEADER

    viewers = []
    camera = {
        "type": "ViewerCameraMessage", "wxyz": (1.0, 0.0, 0.0, 0.0), "position": (0.0, -0.3, 0.3), "fov": 1.0,
        "near": 0.01, "far": 10.0, "image_height": 480, "image_width": 640, "look_at": (0.0, 0.0, 0.0),
        "up_direction": (0.0, 0.0, 1.0),
    }  # fmt: skip
    for _ in range(count):
        deadline = time.monotonic() + 30.0
        while True:
            try:
                ws = connect(
                    f"ws://127.0.0.1:{port}/",
                    subprotocols=[f"viser-v{viser.__version__}"],  # type: ignore[list-item]
                    additional_headers={SECRET_HEADER: secret} if secret is not None else None,
                    max_size=None,
                )
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)
        threading.Thread(target=_drain, args=(ws,), daemon=True, name="bench-viewer").start()
        ws.send(msgspec.msgpack.encode(camera))  # viser counts a client once its first camera message arrives
        viewers.append(ws)
    log(f"{count} dashboard viewer(s) connected")
    return viewers


def _config(system: HeadlessSystem, service: ServiceName) -> dict[str, Any]:
    """A service's configuration values, or {} when it does not answer in time (a figure then reads None)."""
    from app.bus.session import get_config

    try:
        return dict(get_config(system.session, system.keys.app, service, timeout_s=CONFIG_TIMEOUT_S).values)
    except NeedleGuideError as exc:
        print(f"[bench bus] no configuration from {service}: {exc}", file=sys.stderr, flush=True)
        return {}


@contextlib.contextmanager
def _running(system: HeadlessSystem) -> Iterator[HeadlessSystem]:
    """``with system:``, but stopped also when its start fails part-way (a service that never announced
    itself): otherwise the processes started so far and the harness's open session outlive the bench."""
    try:
        yield system.start(START_TIMEOUT_S)
    finally:
        system.stop()


def run_bus_benchmark(
    *,
    duration_s: float = 10.0,
    scenario: str = "sh26-port",
    stale_periods: int = 3,
    ui: bool = True,
    viewers: int = 1,
) -> dict[str, Any]:
    """Run the system for ``duration_s`` of recording and return the figures (module docstring)."""
    from app.bus.session import EVENT, declare_publisher, declare_subscriber, free_tcp_port

    def log(line: str) -> None:
        print(f"[bench bus] {line}", file=sys.stderr, flush=True)

    settings = Settings(scenario=scenario, stale_periods=stale_periods)
    states, mtm = _Collector(), _Collector()
    services = HEADLESS + (UI if ui else ())
    with contextlib.ExitStack() as stack:
        tmp = stack.enter_context(tempfile.TemporaryDirectory(prefix="needleguide-bench-"))
        stack.enter_context(_stdout_to_stderr())
        system = HeadlessSystem(settings, services=services)
        # The router as a process of its own: this one decodes two 1 kHz streams in Python, and an embedded
        # router's network threads would wait on that (app.services.router).
        router = stack.enter_context(router_process(system.endpoint))
        dashboard_port = free_tcp_port()
        env = {
            "NEEDLEGUIDE_DASHBOARD_PORT": str(dashboard_port),
            "NEEDLEGUIDE_API_PORT": str(free_tcp_port()),
            "NEEDLEGUIDE_API_DATABASE_URL": f"sqlite:///{tmp}/records.sqlite3",
            "NEEDLEGUIDE_API_RECORDINGS_DIR": tmp,
        }
        system.launcher = Launcher(
            system.settings, services=services, router=system.endpoint, out=system.log, extra_env=env
        )
        with _running(system):
            app, robot = system.keys.app, system.keys.robot
            optimum = system.wait_for(app.optimiser_optimum, JsonCodec(Optimum), lambda m: m.feasible, START_TIMEOUT_S)
            secret = system.launcher.dashboard_secret
            open_viewers = _connect_viewers(dashboard_port, viewers, log, secret=secret) if ui and viewers > 0 else []
            counters = system.counters
            subs: list[Any] = [
                declare_subscriber(
                    system.session, app.guidance_state, JsonCodec(GuidanceState), states, counters=counters
                ),
                declare_subscriber(system.session, robot.mtm_measured_js, _HeaderStamp(), mtm, counters=counters),
            ]
            system.engage_guidance(20.0)
            assert optimum.z_star is not None
            hand_z = (min(1.0, optimum.z_star[0] + 0.05), optimum.z_star[1])
            system.publish(app.sim_hand, JsonCodec(SimHand), SimHand(stamp=time.time(), z=hand_z, reach_duration_s=2.0))
            nudge = declare_publisher(system.session, app.command("needle_nudge"), JsonCodec(NeedleNudge), qos=EVENT)
            enable = declare_publisher(
                system.session, app.command("guidance_enable"), JsonCodec(GuidanceEnable), qos=EVENT
            )
            pids = {name: s.pid for name, s in system.launcher.services.items() if s.pid is not None}
            pids["bench"], pids["router"] = os.getpid(), router.pid
            sim_before = _config(system, "sim")
            guidance_config = _config(system, "guidance")
            cpu_before = {name: _cpu_seconds(pid) for name, pid in pids.items()}
            load_before = os.getloadavg()
            log(f"recording {duration_s:g} s with {', '.join(services)} running")
            states.recording = mtm.recording = True
            started = time.monotonic()
            end = started + duration_s
            k = reenables = 0
            operator = _Operator()
            while time.monotonic() < end:
                shift = (NUDGE_M if k % 2 == 0 else -NUDGE_M, 0.0, 0.0)
                nudge.put(NeedleNudge(stamp=time.time(), translation_m=shift, rotation_rad=(0.0, 0.0, 0.0)))
                k += 1
                if operator.presses_enable(states.newest(), time.monotonic()):
                    enable.put(GuidanceEnable(stamp=time.time(), enabled=True))
                    reenables += 1
                time.sleep(NUDGE_EVERY_S)
            states.recording = mtm.recording = False
            elapsed = time.monotonic() - started
            cpu_after = {name: _cpu_seconds(pid) for name, pid in pids.items()}
            load_after = os.getloadavg()
            sim_after = _config(system, "sim")
            guidance_after = _config(system, "guidance")
            nudge.close()
            enable.close()
            for sub in subs:
                sub.close()
            for ws in open_viewers:
                ws.close()
    cpu = {
        name: round(100.0 * (cpu_after[name] - before) / elapsed, 1)  # type: ignore[operator]
        for name, before in cpu_before.items()
        if before is not None and cpu_after.get(name) is not None
    }
    figures = _figures([s for _, s in states.taken()], duration_s, k)
    return {
        **figures,
        "re_enables": reenables,
        "mtm_state": _stream_figures(mtm.taken()),
        "sim": _sim_figures(sim_before, sim_after),
        "placement": {
            "guidance": guidance_config.get("placement"),
            "sim": sim_after.get("placement"),
            "router": router.placement,
        },
        "gc": {
            name: {k: config.get(k) for k in ("gc_collections", "gc_max_pause_ms")}
            for name, config in (("guidance", guidance_after), ("sim", sim_after))
        },
        "guidance_periods": {k: guidance_after.get(k) for k in ("input_periods", "timer_periods", "deadline_misses")},
        "cpu_percent": cpu,
        "load_average": {"before": [round(v, 2) for v in load_before], "after": [round(v, 2) for v in load_after]},
        "cpus": os.cpu_count(),
        "machine": machine_kind(),
        "ui_running": ui,
        "viewers": len(open_viewers) if ui else 0,
        "services": list(services),
        "stale_periods": stale_periods,
        "scenario": scenario,
    }


def _stream_figures(samples: list[tuple[float, Any]]) -> dict[str, Any]:
    """Gaps between consecutive MTM states: by their header stamps (when the driver published them) and by
    arrival here. A gap over the watchdog's limit in the stamps means the driver itself fell behind."""
    stamps = [stamp for _, stamp in samples]
    arrivals = [t for t, _ in samples]
    return {
        "received": len(samples),
        "publication_gap_s": _percentiles([b - a for a, b in itertools.pairwise(stamps)]),
        "arrival_gap_s": _percentiles([b - a for a, b in itertools.pairwise(arrivals)]),
        "transport_s": _percentiles([max(0.0, t - s) for t, s in zip(arrivals, stamps, strict=True)]),
    }


def _sim_figures(before: dict[str, Any], after: dict[str, Any]) -> dict[str, Any]:
    def delta(name: str) -> int | None:
        a, b = after.get(name), before.get(name)
        return int(a - b) if isinstance(a, int | float) and isinstance(b, int | float) else None

    periods, late = delta("periods"), delta("late_periods")
    return {
        "periods": periods,
        "late_periods": late,
        "late_fraction": late / periods if periods and late is not None else None,
        "dropped_steps": delta("dropped_steps"),
    }


def _counted(states: list[GuidanceState], name: str) -> int | None:
    """How much a cumulative count of the guidance state grew over the recording."""
    return getattr(states[-1], name) - getattr(states[0], name) if states else None


def _figures(states: list[GuidanceState], duration_s: float, nudges: int) -> dict[str, Any]:
    seqs = [s.seq for s in states]
    lost = int(sum(max(0, b - a - 1) for a, b in itertools.pairwise(seqs)))
    with_stats = [s for s in states if s.stats is not None]
    # Per MTM state, its resulting command: the first period that used it (a timer period may reuse it).
    first_use: dict[float, GuidanceState] = {}
    for s in with_stats:
        if s.stats is not None and s.stats.input_stamp is not None:
            first_use.setdefault(s.stats.input_stamp, s)
    full = [s.stamp - stamp for stamp, s in first_use.items()]
    inner = [s.stats.latency_s for s in first_use.values() if s.stats and s.stats.latency_s is not None]
    misses = loops = 0
    if len(with_stats) >= 2:
        first, last = with_stats[0].stats, with_stats[-1].stats
        assert first is not None and last is not None
        misses, loops = last.deadline_misses - first.deadline_misses, last.loops - first.loops
    latched = sum(1 for a, b in itertools.pairwise(states) if not _latched(a) and _latched(b))
    # While enabled: the operator wants the cue (not switched off) and both arms are up; a dropout, a latched fault
    # or a missing target then count as time not engaged.
    wanted = [s for s in states if s.fault_kind not in (FaultKind.OFF, FaultKind.WAITING, FaultKind.NOT_READY)]
    return {
        "duration_s": duration_s,
        "states_received": len(states),
        "state_rate_hz": len(states) / duration_s,
        "mtm_states_commanded": len(first_use),  # distinct MTM states a command was computed from
        "latency_mtm_state_to_command_s": _percentiles([max(0.0, v) for v in full]),
        "latency_in_guidance_s": _percentiles(inner),
        "period_compute_s": _percentiles([s.stats.compute_s for s in first_use.values() if s.stats]),
        "loop_periods": loops,
        "missed_deadlines": misses,
        "missed_deadline_fraction": misses / loops if loops else None,
        "messages_lost": lost,
        "dropouts": _counted(states, "dropouts"),
        "latched_faults": _counted(states, "latched_faults"),
        "latched_faults_seen": latched,  # transitions into a latched fault among the states received here
        "fault_kinds": dict(Counter(s.fault_kind for s in states if s.fault_kind)),
        "fault_reasons": sorted({(s.fault or "")[:60] for s in states if _latched(s)})[:5],
        "engaged_fraction": sum(1 for s in states if s.enabled) / len(states) if states else 0.0,
        "engaged_fraction_while_enabled": sum(1 for s in wanted if s.enabled) / len(wanted) if wanted else None,
        "needle_nudges": nudges,
        "targets": BUS_TARGETS,
    }
