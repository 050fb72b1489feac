"""``needleguide up``: the whole system on one machine, each service in its own OS process.

On the embedded default the launcher opens a Zenoh router inside its own process (listening on
``tcp/127.0.0.1:7447`` unless told otherwise; multicast scouting off), then starts one process per
service with ``needleguide service NAME --connect ENDPOINT`` and supervises them: a service that
exits is restarted (with a back-off that grows to ``MAX_BACKOFF_S`` if it keeps dying), the others keep
running, and every restart is printed. With ``router=`` the services connect to a standard Zenoh
router (``zenohd`` or the ``eclipse/zenoh`` image) instead and nothing else changes. Ctrl-C (or
SIGTERM) stops everything: SIGTERM to each child, SIGKILL after ``STOP_TIMEOUT_S``.

Unless headless, the system also runs the 3D dashboard (viser, on 127.0.0.1 only) and the front door
(``api``), the one address a browser opens: it proxies the dashboard under ``/view/``. On the embedded
default (no tokens configured) :func:`plan_front_door` makes one fresh token per role, hands them to the
``api`` child as ``NEEDLEGUIDE_API_TOKENS`` and gives the sign-in links to print, as Jupyter does. Whenever it
runs the dashboard, the launcher makes a fresh secret for the run (``NEEDLEGUIDE_DASHBOARD_SECRET``, 32 random
bytes, :attr:`Launcher.dashboard_secret`) that the front door presents to it and without which the dashboard
refuses every request (:mod:`app.dashboard.gate`).
"""

from __future__ import annotations

import json
import os
import secrets
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, TextIO

from pydantic import SecretStr

from app.errors import NeedleGuideError
from app.services.settings import DEFAULT_ROUTER, Settings

if TYPE_CHECKING:
    from app.api.settings import ApiSettings

__all__ = [
    "HEADLESS_SERVICES",
    "UI_SERVICES",
    "FrontDoorPlan",
    "KernelsFailed",
    "Launcher",
    "ManagedService",
    "plan_front_door",
    "prepare_kernels",
    "service_command",
    "services_for",
]

HEADLESS_SERVICES: tuple[str, ...] = ("sim", "optimiser", "guidance", "grasp")
UI_SERVICES: tuple[str, ...] = ("dashboard", "api")  # the 3D scene, and the front door that proxies it


def services_for(settings: Settings, *, headless: bool = True) -> tuple[str, ...]:
    """The services of a profile: a real dVRK (``dvrk``) brings its own arms, so no simulator; UI unless headless."""
    services = HEADLESS_SERVICES if settings.profile == "sim" else tuple(s for s in HEADLESS_SERVICES if s != "sim")
    return services if headless else services + UI_SERVICES


@dataclass(frozen=True)
class FrontDoorPlan:
    """Where the browser goes: the front door's address, the sign-in links, and the ``api`` child's environment."""

    url: str  # http://127.0.0.1:PORT/
    port: int
    links: dict[str, str]  # role -> sign-in link; empty when the tokens come from configuration
    env: dict[str, str]  # NEEDLEGUIDE_API_TOKENS when the tokens were generated here


def plan_front_door(api: ApiSettings) -> FrontDoorPlan:
    """The front door of ``api``; with no tokens configured (the embedded default), one fresh token per role."""
    from app.api.settings import generate_tokens, sign_in_links

    url = f"http://127.0.0.1:{api.port}/"
    if api.tokens:  # configured tokens stay in the configuration, never in the terminal
        return FrontDoorPlan(url=url, port=api.port, links={}, env={})
    tokens = generate_tokens()
    env = {"NEEDLEGUIDE_API_TOKENS": json.dumps({token: grant.model_dump() for token, grant in tokens.items()})}
    links = sign_in_links(api.model_copy(update={"tokens": tokens}))
    return FrontDoorPlan(url=url, port=api.port, links=links, env=env)


MIN_BACKOFF_S = 0.5
MAX_BACKOFF_S = 5.0
STABLE_AFTER_S = 10.0  # a service that ran this long has its back-off reset
STOP_TIMEOUT_S = 3.0


COMPILING_MESSAGE = "compiling kernels, first start only: about a minute"


class KernelsFailed(NeedleGuideError):
    """``python -m app.precompile`` failed: no service could run its kernels either."""


def prepare_kernels(out: TextIO | None = None) -> float:
    """Compile the numba kernels before any service starts, unless numba's cache already holds them; seconds taken.

    Otherwise every service of a fresh checkout compiles the same kernels at its first solve, all at once, and
    nothing says why the first optimum takes a minute. In a child process, so the launcher does not carry numba
    and Pinocchio for its whole life. With the cache up to date each service loads its kernels itself.
    """
    from app.precompile import kernels_cached

    out = out or sys.stdout
    if kernels_cached():
        print("[needleguide] kernels: compiled, in numba's cache", file=out, flush=True)
        return 0.0
    print(f"[needleguide] {COMPILING_MESSAGE}", file=out, flush=True)
    start = time.monotonic()
    done = subprocess.run([sys.executable, "-m", "app.precompile"], capture_output=True, text=True, check=False)
    if done.returncode != 0:
        tail = " | ".join(done.stderr.strip().splitlines()[-3:])
        raise KernelsFailed(f"compiling the kernels failed (python -m app.precompile, code {done.returncode}): {tail}")
    took = time.monotonic() - start
    print(f"[needleguide] kernels ready in {took:.0f} s", file=out, flush=True)
    return took


def service_command(name: str, connect: str) -> list[str]:
    """The command line of one service process (the same that docker/compose files use)."""
    return [sys.executable, "-m", "app.cli", "service", name, "--connect", connect]


def _environment(settings: Settings) -> dict[str, str]:
    """The launcher's settings, handed to the children as ``NEEDLEGUIDE_*`` variables."""
    env = dict(os.environ)
    for name, dumped in settings.model_dump().items():
        value = dumped.get_secret_value() if isinstance(dumped, SecretStr) else dumped
        if name != "connect" and value is not None:
            # pydantic-settings reads complex fields (frames, the registration) from the environment as JSON
            complex_value = isinstance(value, dict | list | tuple)
            env[f"NEEDLEGUIDE_{name.upper()}"] = json.dumps(value) if complex_value else str(value)
    return env


@dataclass
class ManagedService:
    name: str
    process: subprocess.Popen[bytes] | None = None
    started_at: float = 0.0
    restarts: int = 0
    backoff_s: float = MIN_BACKOFF_S
    next_start: float = 0.0
    exit_codes: list[int] = field(default_factory=list)

    @property
    def pid(self) -> int | None:
        return self.process.pid if self.process is not None else None


class Launcher:
    """Starts the router and the services, supervises them, and stops them cleanly."""

    def __init__(
        self,
        settings: Settings,
        *,
        services: Sequence[str] = HEADLESS_SERVICES,
        listen: str = DEFAULT_ROUTER,
        router: str | None = None,
        out: TextIO | None = None,
        command: Callable[[str, str], list[str]] = service_command,
        extra_env: dict[str, str] | None = None,
    ) -> None:
        self.settings = settings
        self.listen = listen
        self.external_router = router
        self.connect = router or listen
        self.services = {name: ManagedService(name) for name in services}
        self.out = out or sys.stdout
        self.command = command
        self.extra_env = dict(extra_env or {})
        # One secret per run, the same for every restart; only the front door (api) presents it to the dashboard.
        self.dashboard_secret: str | None = secrets.token_urlsafe(32) if "dashboard" in self.services else None
        if self.dashboard_secret is not None:
            self.extra_env["NEEDLEGUIDE_DASHBOARD_SECRET"] = self.dashboard_secret
        self.stop_event = threading.Event()
        self._router: Any = None
        self._lock = threading.Lock()

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> None:
        if self.external_router is None:
            from app.bus.session import start_router

            self._router = start_router(self.listen)
            self._say(f"zenoh router listening on {self.listen} (embedded, multicast scouting off)")
        else:
            self._say(f"using the zenoh router at {self.external_router}")
        for service in self.services.values():
            self._spawn(service)

    def supervise_once(self, now: float | None = None) -> None:
        """Restart any service that has exited (after its back-off)."""
        now = time.monotonic() if now is None else now
        with self._lock:
            for service in self.services.values():
                proc = service.process
                if proc is not None and proc.poll() is not None:
                    code = proc.returncode
                    service.exit_codes.append(code)
                    ran = now - service.started_at
                    service.backoff_s = (
                        MIN_BACKOFF_S if ran > STABLE_AFTER_S else min(MAX_BACKOFF_S, service.backoff_s * 2)
                    )
                    service.next_start = now + service.backoff_s
                    service.process = None
                    self._say(
                        f"service {service.name} exited with code {code} after {ran:.1f} s; "
                        f"restarting in {service.backoff_s:.1f} s"
                    )
                if service.process is None and now >= service.next_start and not self.stop_event.is_set():
                    service.restarts += 1 if service.exit_codes else 0
                    self._spawn(service)

    def wait_for_port(self, port: int, timeout_s: float, *, host: str = "127.0.0.1", poll_s: float = 0.1) -> bool:
        """Supervise until something accepts TCP on ``host:port`` (True), or ``timeout_s`` passes or stop (False)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not self.stop_event.is_set():
            try:
                with socket.create_connection((host, port), timeout=poll_s):
                    return True
            except OSError:
                self.supervise_once()
                self.stop_event.wait(poll_s)
        return False

    def handle_signals(self) -> None:
        """From now on SIGINT/SIGTERM (Ctrl-C) ask the launcher to stop (main thread only; else nothing)."""
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                signal.signal(sig, lambda *_: self.stop_event.set())

    def run(self, poll_s: float = 0.1) -> None:
        """Supervise until :meth:`stop` is called or SIGINT/SIGTERM arrives (main thread only)."""
        self.handle_signals()
        while not self.stop_event.wait(poll_s):
            self.supervise_once()
        self.stop()

    def stop(self) -> None:
        self.stop_event.set()
        with self._lock:
            running = [s.process for s in self.services.values() if s.process is not None]
            for proc in running:
                if proc.poll() is None:
                    proc.send_signal(signal.SIGTERM)
            deadline = time.monotonic() + STOP_TIMEOUT_S
            for proc in running:
                try:
                    proc.wait(timeout=max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
            for service in self.services.values():
                service.process = None
        if self._router is not None:
            self._router.close()
            self._router = None
        self._say("stopped")

    # ------------------------------------------------------------------ helpers
    def _spawn(self, service: ManagedService) -> None:
        env = {**_environment(self.settings), **self.extra_env}
        if service.name not in UI_SERVICES:  # the dashboard's secret is for it and the front door only
            env.pop("NEEDLEGUIDE_DASHBOARD_SECRET", None)
        service.process = subprocess.Popen(self.command(service.name, self.connect), env=env)
        service.started_at = time.monotonic()
        again = f" (restart #{service.restarts})" if service.restarts else ""
        self._say(f"started {service.name} (pid {service.process.pid}){again}")

    def _say(self, line: str) -> None:
        print(f"[needleguide] {line}", file=self.out, flush=True)

    def __enter__(self) -> Launcher:
        self.start()
        return self

    def __exit__(self, *_: object) -> None:
        self.stop()
