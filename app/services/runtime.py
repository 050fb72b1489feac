"""What every service process shares: logging, CPU placement, the session, the liveliness token, clean shutdown.

``run_service(name, settings, body)`` first places the process (:func:`place_process`: CPU affinity and,
for the 1 kHz services, real-time scheduling), then opens a client session to ``settings.connect``
(retrying while the router comes up), declares ``needleguide/alive/<name>``, installs SIGINT/SIGTERM
handlers that set ``ctx.stop``, and calls ``body(ctx)``, which returns when ``ctx.stop`` is set. A body
that raises is logged and the process exits non-zero, so the launcher restarts it.

Placement comes first so that every thread the process starts afterwards, zenoh's network threads
included, inherits it (Linux schedules threads, and a new thread takes its creator's policy and CPUs).
:class:`GcPacer` moves Python's garbage collection of a periodic loop to the loop's idle time.
"""

from __future__ import annotations

import contextlib
import gc
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from types import FrameType
from typing import Any

from app.bus.counters import MessageCounters
from app.bus.errors import SessionError
from app.bus.keys import BusKeys, ServiceName
from app.services.settings import Settings

__all__ = [
    "GcPacer",
    "Placement",
    "ServiceContext",
    "configure_logging",
    "pace",
    "place_process",
    "router_placement",
    "run_service",
    "start_placed_router",
    "stop_with_parent",
]

CONNECT_TIMEOUT_S = 10.0
# SCHED_FIFO priorities of the 1 kHz services (1-99; the kernel's own threads sit at 50 and above only
# for interrupts on PREEMPT_RT): the guidance preempts the simulator, whose state it is waiting for.
REALTIME_PRIORITY: dict[str, int] = {"guidance": 60, "sim": 50}
REALTIME_NICE = -10  # the fallback when SCHED_FIFO is refused but raising the priority is allowed
PR_SET_PDEATHSIG = 1  # prctl(2) option: the signal this process gets when its parent dies
ROUTER_PRIORITY = 55  # an embedded router's threads (router_placement): between the simulator and the guidance


def configure_logging(name: str, level: int = logging.INFO) -> logging.Logger:
    """One line per record on stderr, prefixed with the service name (stdout stays for JSON)."""
    root = logging.getLogger()
    if not any(getattr(h, "_needleguide", False) for h in root.handlers):
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter(f"%(asctime)s {name} %(levelname)s %(name)s: %(message)s"))
        handler._needleguide = True  # type: ignore[attr-defined]
        root.addHandler(handler)
    root.setLevel(level)
    return logging.getLogger(f"app.services.{name}")


@dataclass(frozen=True)
class Placement:
    """Where a service process runs, as applied: its CPUs (None: any) and its scheduling."""

    cpus: tuple[int, ...] | None
    scheduling: str  # "SCHED_FIFO 60", "nice -10" or "default"
    notes: tuple[str, ...] = ()  # what was refused, and why

    def describe(self) -> str:
        cpus = "any CPU" if self.cpus is None else "CPU " + ",".join(str(c) for c in self.cpus)
        return f"{cpus}, {self.scheduling}" + "".join(f"; {n}" for n in self.notes)


def _layout_cpus(name: str, layout: str, available: list[int]) -> tuple[int, ...] | None:
    """The CPUs of service ``name`` under ``layout`` (Settings.cpu_layout), or None for no affinity."""
    if layout == "off" or len(available) < 2:
        return None
    last, before = available[-1], available[-2]
    if layout == "split":  # each 1 kHz service has a CPU to itself whenever it is runnable (FIFO preempts)
        return {"guidance": (last,), "sim": (before,)}.get(name)
    if name in REALTIME_PRIORITY:  # isolated: the 1 kHz services share the last CPU, nobody else runs there
        return (last,)
    return tuple(available[:-1])


def place_process(name: str, settings: Settings) -> Placement:
    """Apply ``settings.cpu_layout`` and, for the 1 kHz services with ``settings.realtime``, SCHED_FIFO.

    Falls back cleanly: where SCHED_FIFO is refused (no root or CAP_SYS_NICE, or a container without
    real-time budget) a negative nice is tried, then nothing; where affinity is refused it is left alone.
    The result says what was applied and what was refused. Linux schedules threads, so it is applied to
    every thread the process has (libraries start some at import) and new threads inherit it (SCHED_FIFO
    without ``SCHED_RESET_ON_FORK``, which would drop it for new threads too). Called by :func:`run_service`
    before the session starts zenoh's threads; the services start no child processes.
    """
    notes: list[str] = []
    cpus: tuple[int, ...] | None = None
    threads = _threads()
    try:
        available = sorted(os.sched_getaffinity(0))
        wanted = _layout_cpus(name, settings.cpu_layout, available)
        if wanted is not None:
            _each(threads, lambda tid: os.sched_setaffinity(tid, wanted))
            cpus = wanted
    except (OSError, AttributeError) as exc:
        notes.append(f"CPU affinity refused ({exc})")
    scheduling = "default"
    priority = REALTIME_PRIORITY.get(name)
    if settings.realtime and priority is not None:
        try:
            _each(threads, lambda tid: os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority)))
            scheduling = f"SCHED_FIFO {priority}"
        except (OSError, AttributeError) as exc:
            notes.append(f"SCHED_FIFO refused ({exc})")
            try:
                _each(threads, lambda tid: os.setpriority(os.PRIO_PROCESS, tid, REALTIME_NICE))
                scheduling = f"nice {REALTIME_NICE}"
            except OSError as nice_exc:
                notes.append(f"nice {REALTIME_NICE} refused ({nice_exc})")
    elif os.sched_getscheduler(0) in (os.SCHED_FIFO, os.SCHED_RR):
        # Started by a real-time thread (a router's, say): a service that is not 1 kHz must not keep that.
        _each(threads, lambda tid: os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0)))
        notes.append("inherited real-time scheduling dropped")
    return Placement(cpus, scheduling, tuple(notes))


def start_placed_router(listen: str | Sequence[str], settings: Settings, *, config_file: str | None = None) -> Any:
    """:func:`app.bus.session.start_router`, with the router's threads placed by :func:`router_placement`.

    The router is opened from a short-lived thread of its own, so its network threads inherit the placement
    and nothing else of the calling process does (in particular no child process the caller starts later).
    A client session opened and closed there too starts the rest of zenoh's shared network threads, which
    would otherwise be started later by whichever thread first needs them. Returns ``(router, placement)``.
    """
    from app.bus.session import open_session, start_router

    result: list[Any] = []
    failure: list[BaseException] = []

    def start() -> None:
        try:
            with router_placement(settings) as placement:
                router = start_router(listen, config_file=config_file)
                endpoint = listen if isinstance(listen, str) else listen[0]
                open_session(connect=endpoint, config_file=config_file).close()
            result.append((router, placement))
        except BaseException as exc:  # re-raised in the caller's thread
            failure.append(exc)

    thread = threading.Thread(target=start, name="router-start")
    thread.start()
    thread.join()
    if failure:
        raise failure[0]
    return result[0]


@contextlib.contextmanager
def router_placement(settings: Settings) -> Iterator[str]:
    """Threads started inside this block are placed as an embedded Zenoh router's should be (the launcher's).

    With ``settings.realtime`` they run SCHED_FIFO ``ROUTER_PRIORITY``, so they forward the 1 kHz streams
    even when the CPUs are busy, like the 1 kHz services at either end; under ``settings.cpu_layout``
    "split" or "isolated" they run on the guidance's CPU (the simulator's is left to the simulator). The
    calling thread gets its own scheduling back at the end. Yields what was applied, and why not where
    refused (then nothing changes). Child processes started inside would inherit it too: prefer
    :func:`start_placed_router`.
    """
    notes: list[str] = []
    cpus = _layout_cpus("guidance", settings.cpu_layout, sorted(os.sched_getaffinity(0)))
    before_cpus = os.sched_getaffinity(0)
    before = os.sched_getscheduler(0), os.sched_getparam(0)
    scheduling = "default"
    try:
        if cpus is not None:
            os.sched_setaffinity(0, cpus)
        if settings.realtime:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(ROUTER_PRIORITY))
            scheduling = f"SCHED_FIFO {ROUTER_PRIORITY}"
    except (OSError, AttributeError) as exc:
        notes.append(f"refused: {exc}")
    try:
        yield Placement(cpus, scheduling, tuple(notes)).describe()
    finally:
        os.sched_setscheduler(0, before[0], before[1])
        os.sched_setaffinity(0, before_cpus)


def _each(threads: list[int], apply: Callable[[int], None]) -> None:
    """``apply`` to each thread id; one that ended meanwhile is skipped, any other refusal raises."""
    for tid in threads:
        try:
            apply(tid)
        except ProcessLookupError:
            if tid == 0:
                raise


def _threads() -> list[int]:
    """Kernel ids of this process's threads (the calling one first); just the process where /proc is missing."""
    try:
        others = sorted(int(t) for t in os.listdir("/proc/self/task") if int(t) != threading.get_native_id())
    except OSError:
        return [0]
    return [0, *others]


class GcPacer:
    """Python's cyclic garbage collector, run by a periodic loop in its idle time instead of at random.

    ``start()`` freezes what start-up built (later collections skip it) and switches automatic collection
    off; the loop then calls ``after_period(now_s, next_due_s)`` once a period. Every ``young_every``
    periods it collects the young generation, every ``full_every_s`` everything, each only when the next
    period is at least ``min_idle_s`` away (else at a later period). Pauses are measured, so the config
    can show them. Objects without reference cycles are still freed at once by reference counting.
    """

    def __init__(self, *, young_every: int = 100, full_every_s: float = 30.0, min_idle_s: float = 3e-4) -> None:
        self.young_every = young_every
        self.full_every_s = full_every_s
        self.min_idle_s = min_idle_s
        self.collections = 0
        self.max_pause_s = 0.0
        self._periods = 0
        self._next_full_s = time.monotonic() + full_every_s
        self._running = False

    def start(self) -> None:
        gc.collect()
        gc.freeze()
        gc.disable()
        self._running = True

    def after_period(self, now_s: float, next_due_s: float) -> None:
        if not self._running:
            return
        self._periods += 1
        if next_due_s - now_s < self.min_idle_s:
            return
        generation = None
        if now_s >= self._next_full_s:
            generation, self._next_full_s = 2, now_s + self.full_every_s
        elif self._periods >= self.young_every:
            generation = 1  # generations 0 and 1: what the last young_every periods left in cycles
        if generation is None:
            return
        self._periods = 0
        start = time.perf_counter()
        gc.collect(generation)
        self.max_pause_s = max(self.max_pause_s, time.perf_counter() - start)
        self.collections += 1

    def config_values(self) -> dict[str, float | int]:
        return {"gc_collections": self.collections, "gc_max_pause_ms": round(1e3 * self.max_pause_s, 3)}


@dataclass
class ServiceContext:
    name: ServiceName
    settings: Settings
    session: Any  # zenoh.Session
    keys: BusKeys
    log: logging.Logger
    counters: MessageCounters = field(default_factory=MessageCounters)
    stop: threading.Event = field(default_factory=threading.Event)
    closers: list[Callable[[], None]] = field(default_factory=list)
    placement: Placement | None = None  # what place_process applied

    def on_close(self, closer: Callable[[], None]) -> None:
        """Run ``closer`` at shutdown (publishers, subscribers, tokens), last registered first."""
        self.closers.append(closer)


def _open_with_retry(settings: Settings, log: logging.Logger) -> Any:
    from app.bus.session import open_session

    connect = settings.connect
    deadline = time.monotonic() + CONNECT_TIMEOUT_S
    while True:
        try:
            return open_session(connect=connect, config_file=settings.zenoh_config)
        except SessionError as exc:
            if time.monotonic() > deadline:
                raise
            log.info("waiting for the router at %s (%s)", connect, exc)
            time.sleep(0.2)


def pace(period_s: float, next_deadline: float) -> float:
    """Sleep to ``next_deadline`` (monotonic) and return the one after it; never busy-waits.

    Zenoh's Python callbacks need the GIL: a busy-waiting loop starves them (see docs/bus.md). If the
    deadline has already passed by more than a period, the schedule restarts from now (no burst).
    """
    now = time.monotonic()
    delay = next_deadline - now
    if delay > 0:
        time.sleep(delay)
        return next_deadline + period_s
    # Late: no sleep, but give the CPU to the process's other threads of the same priority for a moment. A
    # real-time (SCHED_FIFO) loop is never preempted by them, so zenoh's network threads would otherwise wait
    # until it is on time again to deliver and send.
    os.sched_yield()
    return (now + period_s) if -delay > period_s else next_deadline + period_s


def stop_with_parent(log: logging.Logger) -> None:
    """Ask Linux for SIGTERM when the process that started this one dies (``PR_SET_PDEATHSIG``).

    A launcher killed outright (SIGKILL, a crashed test run) cannot stop its services; orphans would keep
    simulating and publishing, the 1 kHz ones at real-time priority. Elsewhere (no prctl) nothing is done.
    """
    import ctypes
    import ctypes.util

    parent = os.getppid()
    if parent <= 1:  # started by init (a container's entry point) or already orphaned: nothing to follow
        return
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        if libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0) != 0:
            raise OSError(ctypes.get_errno(), "prctl(PR_SET_PDEATHSIG) failed")
    except (OSError, AttributeError) as exc:
        log.info("will not stop with the parent process: %s", exc)
        return
    if os.getppid() != parent:  # the parent died before the request took effect
        os.kill(os.getpid(), signal.SIGTERM)


def run_service(name: ServiceName, settings: Settings, body: Callable[[ServiceContext], None]) -> int:
    from app.bus.session import declare_alive

    log = configure_logging(name)
    stop_with_parent(log)
    placement = place_process(name, settings)
    log.info("placement: %s", placement.describe())
    try:
        session = _open_with_retry(settings, log)
    except SessionError as exc:
        log.error("%s", exc)
        return 3
    ctx = ServiceContext(
        name=name, settings=settings, session=session, keys=settings.bus_keys(), log=log, placement=placement
    )

    def _stop(signum: int, _frame: FrameType | None) -> None:
        log.info("signal %d: stopping", signum)
        ctx.stop.set()

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _stop)
        signal.signal(signal.SIGINT, _stop)
    token = declare_alive(session, ctx.keys.app, name)
    log.info("up, connected to %s", settings.connect)
    code = 0
    try:
        body(ctx)
    except Exception:
        log.exception("service %s failed", name)
        code = 1
    finally:
        for closer in reversed(ctx.closers):
            try:
                closer()
            except Exception:  # shutdown must go on
                log.exception("while closing")
        token.undeclare()
        session.close()
        log.info("stopped; message counts %s", ctx.counters.snapshot())
    return code
