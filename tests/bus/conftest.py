"""Bus fixtures: an embedded router on a free loopback port and client sessions, all closed after each test."""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from typing import Generic, TypeVar

import pytest
import zenoh

from app.bus.errors import SessionError
from app.bus.session import free_tcp_port, open_session, start_router, tcp_endpoint

T = TypeVar("T")

EVENT_TIMEOUT_S = 5.0  # generous: the machine has 2 cores and other suites may run beside this one


@pytest.fixture
def router_endpoint() -> Iterator[str]:
    """An embedded router on 127.0.0.1 and a free port (retried if another process takes the port first)."""
    last: SessionError | None = None
    for _ in range(5):
        endpoint = tcp_endpoint("127.0.0.1", free_tcp_port())
        try:
            router = start_router(endpoint)
        except SessionError as exc:
            last = exc
            continue
        with router:
            yield endpoint
        return
    raise last or SessionError("no free port")


@pytest.fixture
def connect(router_endpoint: str) -> Iterator[Callable[[], zenoh.Session]]:
    """Factory of client sessions connected to the router; every one is closed after the test."""
    sessions: list[zenoh.Session] = []

    def make() -> zenoh.Session:
        session = open_session(connect=router_endpoint)
        sessions.append(session)
        return session

    yield make
    for session in sessions:
        if not session.is_closed():
            session.close()


@pytest.fixture
def client_a(connect: Callable[[], zenoh.Session]) -> zenoh.Session:
    return connect()


@pytest.fixture
def client_b(connect: Callable[[], zenoh.Session]) -> zenoh.Session:
    return connect()


class Collector(Generic[T]):
    """Thread-safe list filled from zenoh callbacks; ``wait_for(n)`` blocks on a condition, not a sleep."""

    def __init__(self) -> None:
        self.items: list[T] = []
        self._condition = threading.Condition()

    def __call__(self, item: T) -> None:
        with self._condition:
            self.items.append(item)
            self._condition.notify_all()

    def wait_for(self, count: int, timeout_s: float = EVENT_TIMEOUT_S) -> bool:
        with self._condition:
            return self._condition.wait_for(lambda: len(self.items) >= count, timeout_s)
