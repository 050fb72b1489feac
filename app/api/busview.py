"""The front door's view of the bus: the newest optimum, guidance state, grasp taken and stitch outcome,
which services are alive, the commands it may send, and queries of the services' configurations.

Zenoh calls back on its own threads; everything here is guarded by one condition variable, which also
lets a request wait for the next grasp taken or stitch outcome after it sent ``accept_grasp``, or for the
answer to its ``run_stitch`` (a preview outcome or a refusal with its request id) among the last few.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, Generic, TypeVar

from app.bus.counters import MessageCounters
from app.bus.errors import BusTimeout, RemoteError
from app.bus.keys import BusKeys, CommandName, ServiceName
from app.bus.schemas import (
    COMMAND_SCHEMAS,
    Config,
    ConfigValue,
    GraspTaken,
    GuidanceState,
    JsonCodec,
    Optimum,
    Payload,
    StitchOutcome,
    StitchRefused,
)

if TYPE_CHECKING:
    from app.bus.session import Received

__all__ = ["BusView", "Stamped"]

M = TypeVar("M", bound=Payload)
SUBSCRIBER_WAIT_S = 1.0  # a command publisher waits this long for the service's subscriber to match
RECENT = 16  # messages each slot keeps, so a waiter that matches on a field misses none that came in a burst


class Stamped(Generic[M]):
    """A message, when it arrived (monotonic [s]) and its sequence number on this key (1, 2, ...)."""

    __slots__ = ("arrival_s", "message", "seq")

    def __init__(self, message: M, arrival_s: float, seq: int) -> None:
        self.message = message
        self.arrival_s = arrival_s
        self.seq = seq


class _Slot(Generic[M]):
    def __init__(self) -> None:
        self.latest: Stamped[M] | None = None
        self.seq = 0
        self.recent: deque[Stamped[M]] = deque(maxlen=RECENT)


Wait = tuple["_Slot[Any]", int, Callable[[Any], bool]]  # (slot, after this seq, predicate)


class BusView:
    """Subscriptions, command publishers and config queries of the front door on one session."""

    def __init__(self, session: Any, keys: BusKeys) -> None:
        from app.bus.session import EVENT, declare_alive, declare_publisher, watch_alive

        self.session = session
        self.keys = keys
        self.counters = MessageCounters()
        self._changed = threading.Condition()
        self._alive: set[ServiceName] = set()
        self.optimum: _Slot[Optimum] = _Slot()
        self.guidance: _Slot[GuidanceState] = _Slot()
        self.taken: _Slot[GraspTaken] = _Slot()
        self.outcome: _Slot[StitchOutcome] = _Slot()
        self.refused: _Slot[StitchRefused] = _Slot()
        self.on_taken: list[Callable[[GraspTaken], None]] = []
        self.on_outcome: list[Callable[[StitchOutcome], None]] = []
        app = keys.app
        self._closers: list[Callable[[], None]] = []
        self._subscribe(app.optimiser_optimum, JsonCodec(Optimum), self.optimum, [])
        self._subscribe(app.guidance_view, JsonCodec(GuidanceState), self.guidance, [])
        self._subscribe(app.grasp_taken, JsonCodec(GraspTaken), self.taken, self.on_taken)
        self._subscribe(app.stitch_outcome, JsonCodec(StitchOutcome), self.outcome, self.on_outcome)
        self._subscribe(app.stitch_refused, JsonCodec(StitchRefused), self.refused, [])
        self._publishers = {
            name: declare_publisher(session, app.command(name), JsonCodec(COMMAND_SCHEMAS[name]), qos=EVENT)
            for name in ("accept_grasp", "gains", "run_stitch", "scenario")
        }
        self._closers.extend(pub.close for pub in self._publishers.values())
        watcher = watch_alive(session, app, self._on_alive)
        self._closers.append(watcher.undeclare)
        token = declare_alive(session, app, "api")
        self._closers.append(token.undeclare)

    def close(self) -> None:
        for closer in reversed(self._closers):
            closer()
        self._closers.clear()

    # ------------------------------------------------------------------ subscriptions
    def _subscribe(self, key: str, codec: JsonCodec[M], slot: _Slot[M], hooks: list[Callable[[M], None]]) -> None:
        from app.bus.session import declare_subscriber

        def keep(received: Received[M]) -> None:
            # Hooks first (they write the records database, outside the lock), so a request woken by this
            # message finds its record already written.
            for hook in hooks:
                hook(received.message)
            with self._changed:
                slot.seq += 1
                slot.latest = Stamped(received.message, received.arrival_s, slot.seq)
                slot.recent.append(slot.latest)
                self._changed.notify_all()

        subscriber = declare_subscriber(self.session, key, codec, keep, counters=self.counters)
        self._closers.append(subscriber.close)

    def _on_alive(self, service: ServiceName, alive: bool) -> None:
        with self._changed:
            (self._alive.add if alive else self._alive.discard)(service)
            self._changed.notify_all()

    def alive(self) -> set[ServiceName]:
        with self._changed:
            return set(self._alive)

    def latest(self, slot: _Slot[M]) -> Stamped[M] | None:
        with self._changed:
            return slot.latest

    def seq(self, slot: _Slot[M]) -> int:
        with self._changed:
            return slot.seq

    def wait_after(
        self, slot: _Slot[M], seq: int, timeout_s: float, match: Callable[[M], bool] | None = None
    ) -> M | None:
        """The newest message on ``slot`` numbered after ``seq`` (with ``match``: the first such that matches),
        or None after ``timeout_s``."""
        if match is None:
            found = self.wait_first([(slot, seq, lambda _m: True)], timeout_s, newest=True)
        else:
            found = self.wait_first([(slot, seq, match)], timeout_s)
        return None if found is None else found[1]

    def wait_first(self, waits: Sequence[Wait], timeout_s: float, *, newest: bool = False) -> tuple[int, Any] | None:
        """(index into ``waits``, message): the first message numbered after its wait's seq that its predicate
        accepts, on any of the slots (``newest``: the newest one instead), or None after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        with self._changed:
            while True:
                for index, (slot, seq, predicate) in enumerate(waits):
                    candidates = [s for s in slot.recent if s.seq > seq and predicate(s.message)]
                    if candidates:
                        return index, (candidates[-1] if newest else candidates[0]).message
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return None
                self._changed.wait(remaining)

    # ------------------------------------------------------------------ commands and config
    def send(self, name: CommandName, message: Payload) -> bool:
        """Publish a command; False (nothing sent) if no service subscribes to it."""
        publisher = self._publishers[name]
        if not publisher.wait_for_subscribers(SUBSCRIBER_WAIT_S):
            return False
        publisher.put(message)
        return True

    def config(self, service: ServiceName, *, timeout_s: float = 2.0) -> Config | None:
        """The service's configuration, or None if it is not alive (no wait) or does not answer."""
        from app.bus.session import get_config, wait_for_queryable

        if service not in self.alive():
            return None
        if not wait_for_queryable(self.session, self.keys.app.config_get(service), timeout_s):
            return None
        try:
            return get_config(self.session, self.keys.app, service, timeout_s=timeout_s)
        except (BusTimeout, RemoteError):
            return None

    def config_value(self, service: ServiceName, name: str, *, timeout_s: float = 2.0) -> ConfigValue | None:
        config = self.config(service, timeout_s=timeout_s)
        return None if config is None else config.values.get(name)
