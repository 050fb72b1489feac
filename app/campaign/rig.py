"""The system a campaign item runs against: the real launcher and services, plus what the item needs.

A :class:`Rig` is a :class:`~app.services.harness.HeadlessSystem` (free loopback port, one OS process per
service, client session, liveliness) with, on request: the router as its own process (so it can be
killed), the optimiser with its fault-injection hook, the front door and the 3D dashboard on free ports,
the simulator connected through another endpoint (an impairment relay), and every service's output in
its own log file (stdout stays clean for ``--json``).
"""

from __future__ import annotations

import json
import os
import shlex
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from app.bus.cdr import EMPTY, JOINT_STATE
from app.bus.errors import BusTimeout
from app.bus.messages import EmptyMsg, JointStateMsg
from app.bus.schemas import GuidanceState, JsonCodec, Optimum, SimHand
from app.campaign.analysis import force_N, is_latched
from app.campaign.probe import Probe, Stream
from app.dashboard.roles import SECRET_HEADER
from app.services.harness import HeadlessSystem
from app.services.launcher import Launcher, service_command
from app.services.settings import Settings

__all__ = ["RelayProcess", "Rig", "RigOptions", "RouterProcess", "open_rig", "wait_tcp"]

START_TIMEOUT_S = 180.0  # process start, imports, kernel load, first global search on a loaded 2-core machine
EVENT_TIMEOUT_S = 30.0


@dataclass(frozen=True)
class RigOptions:
    """What to run. ``state_rate_hz``/``stale_periods`` are the simulator's MTM rate and the watchdog's limit;
    the rates default to the Settings' (1 kHz, or ``NEEDLEGUIDE_STATE_RATE_HZ``/``NEEDLEGUIDE_GUIDANCE_RATE_HZ``)."""

    scenario: str = "sh26-port"
    state_rate_hz: float = field(default_factory=lambda: Settings().state_rate_hz)
    guidance_rate_hz: float = field(default_factory=lambda: Settings().guidance_rate_hz)
    realtime: bool = field(default_factory=lambda: Settings().realtime)  # SCHED_FIFO for sim and guidance
    stale_periods: int = 3
    guidance_mode: str = "servo_jf"
    services: tuple[str, ...] = ("sim", "optimiser", "guidance", "grasp")
    external_router: bool = False
    faulty_optimiser: bool = False
    api: bool = False
    dashboard: bool = False
    relay_sim: bool = False  # the simulator reaches the router through an impairment relay (app.campaign.relay)


def wait_tcp(host: str, port: int, timeout_s: float) -> None:
    """Wait until something accepts TCP connections on host:port."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            with socket.create_connection((host, port), timeout=1.0):
                return
        except OSError:
            if time.monotonic() > deadline:
                raise TimeoutError(f"nothing listens on {host}:{port} after {timeout_s:g} s") from None
            time.sleep(0.05)


def wait_http(url: str, timeout_s: float, *, headers: dict[str, str] | None = None) -> None:
    """Wait until ``url`` answers an HTTP GET (with ``headers``) with a status below 500."""
    import httpx

    deadline = time.monotonic() + timeout_s
    while True:
        try:
            if httpx.get(url, headers=headers, timeout=5.0).status_code < 500:
                return
        except httpx.HTTPError:
            pass
        if time.monotonic() > deadline:
            raise TimeoutError(f"{url} did not answer within {timeout_s:g} s")
        time.sleep(0.2)


def endpoint_port(endpoint: str) -> int:
    return int(endpoint.rsplit(":", 1)[1])


class RelayProcess:
    """:mod:`app.campaign.relay` as a child process: 127.0.0.1:``port`` relayed to ``upstream`` (HOST:PORT)."""

    def __init__(self, port: int, upstream: str, log_path: Path) -> None:
        self.port = port
        self.endpoint = f"tcp/127.0.0.1:{port}"
        self._log = log_path.open("ab")
        self.process = subprocess.Popen(
            [sys.executable, "-m", "app.campaign.relay", "--listen", str(port), "--to", upstream],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self._log,
        )
        assert self.process.stdout is not None
        if self.process.stdout.readline().strip() != b"ready":
            raise RuntimeError("the impairment relay did not start")

    def set(self, *, delay_ms: float, loss: float, seed: int = 0) -> None:
        """Change the impairment of both directions (takes effect for chunks read from now on)."""
        assert self.process.stdin is not None and self.process.stdout is not None
        self.process.stdin.write((json.dumps({"delay_ms": delay_ms, "loss": loss, "seed": seed}) + "\n").encode())
        self.process.stdin.flush()
        self.process.stdout.readline()  # its acknowledgement

    def stop(self) -> None:
        if self.process.poll() is None:
            assert self.process.stdin is not None
            self.process.stdin.close()
            try:
                self.process.wait(5.0)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(5.0)
        self._log.close()


class RouterProcess:
    """:mod:`app.campaign.router` as a child process on ``endpoint``."""

    def __init__(self, endpoint: str, log_path: Path) -> None:
        self.endpoint = endpoint
        self.log_path = log_path
        self.process: subprocess.Popen[bytes] | None = None

    def start(self, timeout_s: float = 30.0) -> None:
        with self.log_path.open("ab") as log:
            self.process = subprocess.Popen(
                [sys.executable, "-m", "app.campaign.router", "--listen", self.endpoint], stdout=log, stderr=log
            )
        wait_tcp("127.0.0.1", endpoint_port(self.endpoint), timeout_s)

    def kill(self) -> None:
        if self.process is not None and self.process.poll() is None:
            self.process.send_signal(signal.SIGKILL)
            self.process.wait(10.0)

    def stop(self) -> None:
        if self.process is not None and self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(5.0)
            except subprocess.TimeoutExpired:
                self.kill()


@dataclass
class Rig:
    """A running system: ``system`` (harness), ``probe`` (streams), ``logs`` (one file per service)."""

    options: RigOptions
    system: HeadlessSystem
    probe: Probe
    log_dir: Path
    router: RouterProcess | None = None
    relay: RelayProcess | None = None
    api_url: str | None = None
    api_tokens: dict[Any, str] = field(default_factory=dict)  # role -> token
    api_db: Path | None = None
    dashboard_port: int | None = None
    dashboard_secret: str | None = None  # what the front door presents to the dashboard (app.dashboard.gate)

    @property
    def keys(self) -> Any:
        return self.system.keys

    def pid(self, service: str) -> int | None:
        return self.system.launcher.services[service].pid

    def restarts(self, service: str) -> int:
        return self.system.launcher.services[service].restarts

    def pids(self) -> dict[str, int]:
        return {name: s.pid for name, s in self.system.launcher.services.items() if s.pid is not None}

    def log_text(self, service: str) -> str:
        path = self.log_dir / f"{service}.log"
        return path.read_text(errors="replace") if path.exists() else ""

    def signal(self, service: str, sig: int) -> float:
        """Send ``sig`` to a service process; the wall time just before it was sent."""
        pid = self.pid(service)
        if pid is None:
            raise RuntimeError(f"service {service} is not running")
        t = time.time()
        os.kill(pid, sig)
        return t

    def wait_new_pid(self, service: str, old_pid: int, timeout_s: float = START_TIMEOUT_S) -> int:
        """Wait until the launcher restarted ``service`` (a new pid) and its liveliness token is back."""
        deadline = time.monotonic() + timeout_s
        while True:
            pid = self.pid(service)
            if pid is not None and pid != old_pid:
                break
            if time.monotonic() > deadline:
                raise TimeoutError(f"{service} was not restarted within {timeout_s:g} s")
            time.sleep(0.05)
        self.system.wait_alive([service], max(1.0, deadline - time.monotonic()))
        return pid

    # ------------------------------------------------------------------ streams and a guided grasp
    def guidance_states(self) -> Stream[GuidanceState]:
        return self._stream("guidance", self.keys.app.guidance_state, JsonCodec(GuidanceState))

    def mtm_states(self) -> Stream[JointStateMsg]:
        return self._stream("mtm_js", self.keys.robot.mtm_measured_js, JOINT_STATE)

    def holds(self) -> Stream[EmptyMsg]:
        return self._stream("hold", self.keys.robot.mtm_hold, EMPTY)

    def _stream(self, name: str, key: str, codec: Any) -> Any:
        streams: dict[str, Any] = self.__dict__.setdefault("_streams", {})
        if name not in streams:
            streams[name] = self.probe.listen(key, codec)
        return streams[name]

    def optimum(self, timeout_s: float = START_TIMEOUT_S) -> Optimum:
        return self.system.wait_for(
            self.keys.app.optimiser_optimum, JsonCodec(Optimum), lambda m: m.feasible, timeout_s
        )

    def hand_to(self, z: tuple[float, float], reach_duration_s: float = 2.0) -> None:
        self.system.publish(
            self.keys.app.sim_hand,
            JsonCodec(SimHand),
            SimHand(stamp=time.time(), z=z, reach_duration_s=reach_duration_s),
        )

    def pulling(
        self, *, min_force_N: float = 0.05, timeout_s: float = EVENT_TIMEOUT_S, attempts: int = 10
    ) -> GuidanceState:
        """Engage guidance and wait until it pulls (enabled, |f| >= ``min_force_N``); re-enables after a
        watchdog trip of the loaded machine, up to ``attempts`` times. The pulling state."""
        states = self.guidance_states()
        for _ in range(attempts):
            self.system.engage_guidance(timeout_s)
            mark = len(states)
            try:
                _, _, state = states.wait_for(
                    lambda s: (s.enabled and force_N(s) >= min_force_N) or is_latched(s),
                    timeout_s,
                    after=mark,
                    what="a pulling guidance state",
                )
            except BusTimeout:
                continue
            if state.enabled:
                return state
        raise BusTimeout(self.keys.app.guidance_state, timeout_s, f"a pulling state in {attempts} attempts")

    def guided_reach(self, *, offset: tuple[float, float] = (-0.05, 0.5), reach_duration_s: float = 2.0) -> Optimum:
        """A guided grasp under way: the optimum, guidance on, the hand reaching for a grasp ``offset`` from z*."""
        optimum = self.optimum()
        assert optimum.z_star is not None
        n, alpha = optimum.z_star
        z = (min(max(n + offset[0], 0.0), 1.0), min(max(alpha + offset[1], -1.5), 1.5))
        self.system.engage_guidance(EVENT_TIMEOUT_S)
        self.hand_to(z, reach_duration_s)
        return optimum


def _wrapped(command: Sequence[str], log: Path) -> list[str]:
    """``command`` with stdout and stderr appended to ``log`` (exec: the pid stays the service's)."""
    return ["/bin/sh", "-c", f'exec "$0" "$@" >>{shlex.quote(str(log))} 2>&1', *command]


@contextmanager
def open_rig(options: RigOptions | None = None, *, log_dir: Path | None = None) -> Iterator[Rig]:
    """Start the system of ``options``; stop everything (and the router process) when the block ends."""
    from app.bus.session import free_tcp_port

    opts = options or RigOptions()
    temp = None if log_dir is not None else tempfile.TemporaryDirectory(prefix="needleguide-campaign-")
    logs = log_dir if log_dir is not None else Path(temp.name)  # type: ignore[union-attr]
    logs.mkdir(parents=True, exist_ok=True)
    settings = Settings(
        scenario=opts.scenario,
        state_rate_hz=opts.state_rate_hz,
        guidance_rate_hz=opts.guidance_rate_hz,
        realtime=opts.realtime,
        stale_periods=opts.stale_periods,
        guidance_mode=opts.guidance_mode,
    )
    services = list(opts.services)
    extra_env: dict[str, str] = {}
    api_url, tokens, db = None, {}, None
    if opts.api:
        from app.api.settings import generate_tokens

        grants = generate_tokens()
        port = free_tcp_port()
        db = logs / "records.sqlite3"
        extra_env.update(
            NEEDLEGUIDE_API_PORT=str(port),
            NEEDLEGUIDE_API_TOKENS=json.dumps({t: g.model_dump() for t, g in grants.items()}),
            NEEDLEGUIDE_API_DATABASE_URL=f"sqlite:///{db}",
            NEEDLEGUIDE_API_RECORDINGS_DIR=str(logs / "recordings"),
        )
        api_url, tokens = f"http://127.0.0.1:{port}", {g.role: t for t, g in grants.items()}
        services.append("api")
    dashboard_port = None
    if opts.dashboard:
        dashboard_port = free_tcp_port()
        extra_env["NEEDLEGUIDE_DASHBOARD_PORT"] = str(dashboard_port)
        services.append("dashboard")

    via: dict[str, str] = {}

    def command(name: str, connect: str) -> list[str]:
        connect = via.get(name, connect)
        if name == "optimiser" and opts.faulty_optimiser:
            base = [sys.executable, "-m", "app.campaign.faulty_optimiser", "--connect", connect]
        else:
            base = service_command(name, connect)
        return _wrapped(base, logs / f"{name}.log")

    system = HeadlessSystem(settings, services=services, command=command)
    relay = None
    if opts.relay_sim:
        relay = RelayProcess(free_tcp_port(), f"127.0.0.1:{endpoint_port(system.endpoint)}", logs / "relay.log")
        via["sim"] = relay.endpoint
    router = None
    if opts.external_router:
        router = RouterProcess(system.endpoint, logs / "router.log")
        router.start()
    system.launcher = Launcher(
        system.settings,
        services=services,
        listen=system.endpoint,
        router=system.endpoint if opts.external_router else None,
        out=system.log,
        command=command,
        extra_env=extra_env,
    )
    try:
        system.start(START_TIMEOUT_S)
        if api_url is not None:
            wait_http(f"{api_url}/api/v1/health", START_TIMEOUT_S)
        secret = system.launcher.dashboard_secret
        if dashboard_port is not None:  # an HTTP request: a bare connect is a failed websocket handshake it logs
            headers = {SECRET_HEADER: secret} if secret is not None else None
            wait_http(f"http://127.0.0.1:{dashboard_port}/", START_TIMEOUT_S, headers=headers)
        probe = Probe(system.session, system.counters)
        rig = Rig(opts, system, probe, logs, router, relay, api_url, tokens, db, dashboard_port, secret)
        try:
            yield rig
        finally:
            probe.close()
    finally:
        system.stop()
        if router is not None:
            router.stop()
        if relay is not None:
            relay.stop()
        if temp is not None:
            temp.cleanup()
