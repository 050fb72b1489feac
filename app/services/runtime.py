"""What every service process shares: logging, the session, the liveliness token, clean shutdown.

``run_service(name, settings, body)`` opens a client session to ``settings.connect`` (retrying while
the router comes up), declares ``needleguide/alive/<name>``, installs SIGINT/SIGTERM handlers that
set ``ctx.stop``, and calls ``body(ctx)``, which returns when ``ctx.stop`` is set. A body that
raises is logged and the process exits non-zero, so the launcher restarts it.
"""

from __future__ import annotations

import logging
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from types import FrameType
from typing import Any

from app.bus.counters import MessageCounters
from app.bus.errors import SessionError
from app.bus.keys import BusKeys, ServiceName
from app.services.settings import Settings

__all__ = ["ServiceContext", "configure_logging", "pace", "run_service"]

CONNECT_TIMEOUT_S = 10.0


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
    return (now + period_s) if -delay > period_s else next_deadline + period_s


def run_service(name: ServiceName, settings: Settings, body: Callable[[ServiceContext], None]) -> int:
    from app.bus.session import declare_alive

    log = configure_logging(name)
    try:
        session = _open_with_retry(settings, log)
    except SessionError as exc:
        log.error("%s", exc)
        return 3
    ctx = ServiceContext(name=name, settings=settings, session=session, keys=settings.bus_keys(), log=log)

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
