"""Helpers shared by the service tests: real service processes, an embedded router, message inboxes."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Generic, TypeVar

from app.bus.session import free_tcp_port, start_router, tcp_endpoint

T = TypeVar("T")
START_TIMEOUT_S = 60.0  # process start, imports, kernel load and the first global search on a loaded machine
EVENT_TIMEOUT_S = 20.0


class ServiceProcess:
    """``python -m app.services.<name>`` connected to ``endpoint``; stderr kept in a file for failures."""

    def __init__(self, name: str, endpoint: str, log_dir: Path, env: dict[str, str] | None = None) -> None:
        self.log_path = log_dir / f"{name}.log"
        self._log = self.log_path.open("w")
        # The tests are written against paper-exp1 (the system default is the realistic sh26-port).
        full_env = {**os.environ, "NEEDLEGUIDE_CONNECT": endpoint, "NEEDLEGUIDE_SCENARIO": "paper-exp1", **(env or {})}
        self.process = subprocess.Popen(
            [sys.executable, "-m", f"app.services.{name}"],
            env=full_env,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            cwd=Path(__file__).resolve().parents[2],
        )

    def log(self) -> str:
        self._log.flush()
        return self.log_path.read_text()[-4000:]

    def stop(self) -> int:
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(15.0)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(5.0)
        self._log.close()
        return self.process.returncode


class Inbox(Generic[T]):
    """Messages with their arrival times (monotonic); ``wait_for`` blocks on a condition, never a sleep."""

    def __init__(self) -> None:
        self.items: list[tuple[float, T]] = []
        self._condition = threading.Condition()

    def __call__(self, received: object) -> None:
        now = time.monotonic()
        with self._condition:
            self.items.append((now, received.message))  # type: ignore[attr-defined]
            self._condition.notify_all()

    def wait_for(
        self, predicate: Callable[[T], bool], timeout_s: float = EVENT_TIMEOUT_S, *, after: int = 0
    ) -> tuple[float, T]:
        """The first message from index ``after`` on that satisfies ``predicate``."""
        found: list[tuple[float, T]] = []

        def ready() -> bool:
            found[:] = [item for item in self.items[after:] if predicate(item[1])][:1]
            return bool(found)

        with self._condition:
            if not self._condition.wait_for(ready, timeout_s):
                raise AssertionError(f"no matching message within {timeout_s} s ({len(self.items)} received)")
        return found[0]

    def __len__(self) -> int:
        with self._condition:
            return len(self.items)


def router_on_free_port() -> Iterator[str]:
    """An embedded router on 127.0.0.1 and a free port (retried if another process takes the port first)."""
    for _ in range(5):
        candidate = tcp_endpoint("127.0.0.1", free_tcp_port())
        try:
            router = start_router(candidate)
        except Exception:
            continue
        with router:
            yield candidate
        return
    raise RuntimeError("no free port for the router")
