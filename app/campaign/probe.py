"""A campaign's ears on the bus: every message of a few keys, with its arrival time, to wait on and analyse.

A :class:`Stream` keeps ``(arrival monotonic [s], message)`` for every accepted message of one key and lets
a scenario wait for the first one that satisfies a predicate after a given index (an event, never a sleep).
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable
from typing import Any, Generic, TypeVar

from app.bus.codec import Codec
from app.bus.counters import MessageCounters
from app.bus.errors import BusTimeout

__all__ = ["Probe", "Stream"]

T = TypeVar("T")


class Stream(Generic[T]):
    """Messages of one key in arrival order; thread-safe (zenoh calls ``__call__`` on its threads)."""

    def __init__(self, key: str, *, keep: int = 2_000_000) -> None:
        self.key = key
        self.keep = keep
        self._items: list[tuple[float, T]] = []
        self._condition = threading.Condition()

    def __call__(self, received: Any) -> None:
        now = time.monotonic()
        with self._condition:
            if len(self._items) < self.keep:
                self._items.append((now, received.message))
            self._condition.notify_all()

    def __len__(self) -> int:
        with self._condition:
            return len(self._items)

    def since(self, index: int = 0) -> list[tuple[float, T]]:
        with self._condition:
            return list(self._items[index:])

    def messages(self, index: int = 0) -> list[T]:
        return [m for _, m in self.since(index)]

    def last(self) -> tuple[float, T] | None:
        with self._condition:
            return self._items[-1] if self._items else None

    def wait_for(
        self, predicate: Callable[[T], bool], timeout_s: float, *, after: int = 0, what: str = "matching message"
    ) -> tuple[int, float, T]:
        """(index, arrival, message) of the first message from index ``after`` on that satisfies ``predicate``;
        :class:`BusTimeout` after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        checked = after
        with self._condition:
            while True:
                for i in range(checked, len(self._items)):
                    if predicate(self._items[i][1]):
                        return i, self._items[i][0], self._items[i][1]
                checked = max(checked, len(self._items))
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise BusTimeout(self.key, timeout_s, what)
                self._condition.wait(min(remaining, 0.5))

    def wait_count(self, count: int, timeout_s: float, *, after: int = 0) -> None:
        """Wait until ``count`` messages arrived after index ``after``."""
        self.wait_for(lambda _m: True, timeout_s, after=after + count - 1, what=f"{count} messages")


class Probe:
    """Subscribers on a session, one :class:`Stream` per key; ``close()`` undeclares them."""

    def __init__(self, session: Any, counters: MessageCounters | None = None) -> None:
        self.session = session
        self.counters = counters or MessageCounters()
        self._closers: list[Callable[[], None]] = []

    def listen(self, key: str, codec: Codec[T]) -> Stream[T]:
        from app.bus.session import declare_subscriber

        stream: Stream[T] = Stream(key)
        sub = declare_subscriber(self.session, key, codec, stream, counters=self.counters)
        self._closers.append(sub.close)
        return stream

    def close(self) -> None:
        for closer in reversed(self._closers):
            with contextlib.suppress(Exception):  # the session may be gone already
                closer()
        self._closers.clear()

    def __enter__(self) -> Probe:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()
