"""A headless NeedleGuide for scripts and tests: the whole system on a free port, driven over the bus.

    with HeadlessSystem(Settings(scenario="paper-exp1")) as system:
        optimum = system.wait_for(system.keys.app.optimiser_optimum, JsonCodec(Optimum), lambda m: m.feasible)

The system is the real one (the launcher, its embedded router, one OS process per service); the
harness adds a client session and waits on events (liveliness tokens, received samples), never on
fixed sleeps. ``tests/conftest.py`` wraps it in a pytest fixture.
"""

from __future__ import annotations

import io
import threading
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, Generic, TypeVar

from app.bus.codec import Codec
from app.bus.counters import MessageCounters
from app.bus.errors import BusTimeout
from app.services.launcher import Launcher, service_command, services_for
from app.services.settings import Settings

if TYPE_CHECKING:
    from app.bus.schemas import GuidanceState

__all__ = ["Expectation", "HeadlessSystem"]

T = TypeVar("T")
C = TypeVar("C")
SETTLED_M, SETTLED_RAD = 3e-3, 0.05  # settle_hand: close enough to the target
START_TIMEOUT_S = 60.0  # first start compiles the optimiser's kernel if its cache is cold


class HeadlessSystem:
    """The launcher on a free loopback port plus a client session to drive it."""

    def __init__(
        self,
        settings: Settings | None = None,
        *,
        services: Sequence[str] | None = None,
        command: Callable[[str, str], list[str]] = service_command,
        extra_env: dict[str, str] | None = None,
    ) -> None:
        """``extra_env``: more variables for every service process (e.g. the front door's tokens)."""
        from app.bus.session import free_tcp_port, tcp_endpoint

        self.endpoint = tcp_endpoint("127.0.0.1", free_tcp_port())
        base = settings or Settings()
        self.settings = base.model_copy(update={"connect": self.endpoint})
        self.keys = self.settings.bus_keys()
        self.log = io.StringIO()
        chosen = services_for(self.settings) if services is None else services
        self.launcher = Launcher(
            self.settings, services=chosen, listen=self.endpoint, out=self.log, command=command, extra_env=extra_env
        )
        self.counters = MessageCounters()
        self.session: Any = None
        self._alive: set[str] = set()
        self._alive_changed = threading.Condition()
        self._closers: list[Callable[[], None]] = []
        self._supervisor: threading.Thread | None = None

    # ------------------------------------------------------------------ lifecycle
    def start(self, timeout_s: float = START_TIMEOUT_S) -> HeadlessSystem:
        from app.bus.session import open_session, watch_alive

        self.launcher.start()
        self.session = open_session(connect=self.endpoint)
        watcher = watch_alive(self.session, self.keys.app, self._on_alive)
        self._closers.append(getattr(watcher, "undeclare", lambda: None))
        self._supervisor = threading.Thread(target=self._supervise, name="harness-supervisor", daemon=True)
        self._supervisor.start()
        self.wait_alive(list(self.launcher.services), timeout_s)
        return self

    def stop(self) -> None:
        self.launcher.stop_event.set()
        if self._supervisor is not None:
            self._supervisor.join(timeout=2.0)
        for closer in reversed(self._closers):
            closer()
        if self.session is not None:
            self.session.close()
            self.session = None
        self.launcher.stop()

    def __enter__(self) -> HeadlessSystem:
        return self.start()

    def __exit__(self, *_: object) -> None:
        self.stop()

    def _supervise(self) -> None:
        while not self.launcher.stop_event.wait(0.05):
            self.launcher.supervise_once()

    # ------------------------------------------------------------------ liveliness
    def _on_alive(self, service: str, alive: bool) -> None:
        with self._alive_changed:
            (self._alive.add if alive else self._alive.discard)(service)
            self._alive_changed.notify_all()

    def alive(self) -> set[str]:
        with self._alive_changed:
            return set(self._alive)

    def wait_alive(self, services: Sequence[str], timeout_s: float = START_TIMEOUT_S, *, alive: bool = True) -> None:
        """Wait until every service in ``services`` has (or, with alive=False, has lost) its token."""
        deadline = time.monotonic() + timeout_s
        with self._alive_changed:
            while any((s in self._alive) != alive for s in services):
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    missing = sorted(set(services) - self._alive) if alive else sorted(self._alive & set(services))
                    raise BusTimeout(self.keys.app.alive_all, timeout_s, f"liveliness change for {missing}")
                self._alive_changed.wait(remaining)

    # ------------------------------------------------------------------ traffic
    def publish(self, key: str, codec: Codec[T], message: T) -> None:
        from app.bus.session import EVENT, declare_publisher

        with declare_publisher(self.session, key, codec, qos=EVENT) as pub:
            pub.wait_for_subscribers(5.0)
            pub.put(message)

    def expect(self, key: str, codec: Codec[T], predicate: Callable[[T], bool] = lambda _m: True) -> Expectation[T]:
        """Start listening on ``key`` now; ``.wait()`` later returns the first message that satisfies
        ``predicate``. Declare the expectation before triggering what should produce the message."""
        return Expectation(self, key, codec, predicate)

    def command_until(
        self,
        key: str,
        codec: Codec[C],
        make: Callable[[], C],
        expectation: Expectation[T],
        *,
        timeout_s: float = 20.0,
        every_s: float = 0.3,
    ) -> T:
        """Publish ``make()`` on ``key`` every ``every_s`` until ``expectation`` is met, and return what met
        it. Commands are fire-and-forget and routes through the router come up asynchronously, so the
        first one may find no subscriber yet; :class:`BusTimeout` if nothing answers in ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.publish(key, codec, make())
            if expectation.arrived(every_s):
                return expectation.wait(0.0)
        if expectation.arrived(0.0):
            return expectation.wait(0.0)
        raise BusTimeout(expectation.key, timeout_s, f"matching message after commands on '{key}'")

    def engage_guidance(self, timeout_s: float = 20.0) -> GuidanceState:
        """Send ``guidance_enable`` until the guidance reports itself enabled; that state."""
        from app.bus.schemas import GuidanceEnable, GuidanceState, JsonCodec

        app = self.keys.app
        with self.expect(app.guidance_state, JsonCodec(GuidanceState), lambda m: m.enabled) as enabled:
            return self.command_until(
                app.command("guidance_enable"),
                JsonCodec(GuidanceEnable),
                lambda: GuidanceEnable(stamp=time.time(), enabled=True),
                enabled,
                timeout_s=timeout_s,
            )

    def settle_hand(self, timeout_s: float = 20.0) -> GuidanceState:
        """Wait until the MTM is within 3 mm and 0.05 rad of the guidance's target or has stopped moving,
        re-enabling the guidance after a fault (a loaded machine trips the watchdog); the state that
        settled. :class:`BusTimeout` if it does not settle in ``timeout_s``."""
        import queue

        from app.bus.schemas import GuidanceEnable, GuidanceState, JsonCodec
        from app.bus.session import declare_subscriber

        app, states = self.keys.app, queue.Queue[GuidanceState]()
        enable = JsonCodec(GuidanceEnable)
        with declare_subscriber(
            self.session,
            app.guidance_state,
            JsonCodec(GuidanceState),
            lambda r: states.put(r.message),
            counters=self.counters,
        ):
            distances: list[float] = []
            deadline = time.monotonic() + timeout_s
            while time.monotonic() < deadline:
                try:
                    state = states.get(timeout=5.0)
                except queue.Empty:
                    continue
                if not state.enabled or state.distance_m is None:
                    again = GuidanceEnable(stamp=time.time(), enabled=True)
                    self.publish(app.command("guidance_enable"), enable, again)
                    while not states.empty():
                        states.get_nowait()
                    continue
                distances.append(state.distance_m)
                close = state.distance_m < SETTLED_M and (state.orientation_error_rad or 0.0) < SETTLED_RAD
                stopped = len(distances) > 1000 and max(distances[-500:]) - min(distances[-500:]) < 1e-4
                if close or stopped:
                    return state
        raise BusTimeout(app.guidance_state, timeout_s, "settled hand (within 3 mm and 0.05 rad, or still)")

    def wait_for(
        self,
        key: str,
        codec: Codec[T],
        predicate: Callable[[T], bool] = lambda _m: True,
        timeout_s: float = 30.0,
    ) -> T:
        """The first message on ``key`` that satisfies ``predicate``; :class:`BusTimeout` if none comes."""
        with self.expect(key, codec, predicate) as expectation:
            return expectation.wait(timeout_s)


class Expectation(Generic[T]):
    """A subscriber waiting for the first message on one key that satisfies a predicate."""

    def __init__(self, system: HeadlessSystem, key: str, codec: Codec[T], predicate: Callable[[T], bool]) -> None:
        from app.bus.session import declare_subscriber

        self.key = key
        self.predicate = predicate
        self.messages: list[T] = []
        self._event = threading.Event()
        self._subscriber = declare_subscriber(system.session, key, codec, self._on_message, counters=system.counters)

    def _on_message(self, received: Any) -> None:
        if not self._event.is_set() and self.predicate(received.message):
            self.messages.append(received.message)
            self._event.set()

    @property
    def done(self) -> bool:
        return self._event.is_set()

    def arrived(self, timeout_s: float) -> bool:
        """Whether the message has come, waiting at most ``timeout_s``."""
        return self._event.wait(timeout_s)

    def wait(self, timeout_s: float = 30.0) -> T:
        if not self._event.wait(timeout_s):
            raise BusTimeout(self.key, timeout_s, "matching message")
        return self.messages[0]

    def close(self) -> None:
        self._subscriber.close()

    def __enter__(self) -> Expectation[T]:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()
