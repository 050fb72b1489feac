"""Zenoh sessions, publishers, subscribers, liveliness and config queryables: the only module that imports zenoh.

Every session is opened by :func:`open_session` (or :func:`start_router`), so every process on the bus
has the same safe defaults: multicast scouting off and explicit TCP/TLS endpoints, never "all interfaces"
by accident. Publishers and subscribers are typed by a codec (:mod:`app.bus.cdr`, :mod:`app.bus.schemas`):
a publisher encodes, a subscriber decodes, counts (:class:`~app.bus.counters.MessageCounters`) and never
lets an exception escape into zenoh's callback thread.
"""

from __future__ import annotations

import json
import logging
import socket
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Generic, Literal, TypeVar

import zenoh

from app.bus.codec import Codec
from app.bus.counters import MessageCounters
from app.bus.endpoints import DEFAULT_ROUTER_ENDPOINT, check_endpoints, tcp_endpoint
from app.bus.errors import BusTimeout, MessageRejected, RemoteError, SessionError
from app.bus.keys import AppKeys, ServiceName
from app.bus.schemas import Config, ConfigError, ConfigSet, ConfigValue, JsonCodec
from app.bus.watchdog import FreshnessMonitor

__all__ = [
    "BULK",
    "DEFAULT_ROUTER_ENDPOINT",
    "EVENT",
    "SAFETY",
    "SERVO",
    "STATE",
    "ConfigHandlers",
    "Latest",
    "Mode",
    "QoS",
    "Received",
    "TypedPublisher",
    "TypedSubscriber",
    "declare_alive",
    "declare_config",
    "declare_latest",
    "declare_publisher",
    "declare_subscriber",
    "free_tcp_port",
    "get_config",
    "open_session",
    "set_config",
    "start_router",
    "tcp_endpoint",
    "wait_for_queryable",
    "watch_alive",
]

Mode = Literal["client", "peer", "router"]
_log = logging.getLogger("app.bus")
# Express samples travel one per batch, and zenoh's default queue holds 2 batches per priority: a 1 kHz
# stream then drops whenever the sending thread is descheduled for ~2 ms (seen on this 2-core machine).
# 16, zenoh's maximum, gives the 1 kHz priorities (STATE, SERVO) 16 ms of slack before DROP drops.
_STREAM_QUEUE_BATCHES = 16

T = TypeVar("T")


# ---------------------------------------------------------------------------------------------- sessions


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A TCP port the OS just reported free on ``host`` (for tests; another process may still take it)."""
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as probe:
        probe.bind((host, 0))
        return int(probe.getsockname()[1])


def session_config(
    *,
    mode: Mode = "client",
    connect: str | Sequence[str] = (),
    listen: str | Sequence[str] = (),
    config_file: str | None = None,
) -> zenoh.Config:
    """The one Zenoh configuration of NeedleGuide: explicit endpoints, multicast scouting off.

    ``config_file`` (JSON5, e.g. ``docker/zenoh/client.json5``: TLS, credentials) is the base; the
    endpoints, mode and scouting given here are then set on top of it.
    """
    connect_list, listen_list = check_endpoints("connect", connect), check_endpoints("listen", listen)
    if mode not in ("client", "peer", "router"):
        raise SessionError(f"mode {mode!r} is not one of client, peer, router")
    if mode == "client" and not connect_list:
        raise SessionError("a client session needs at least one connect endpoint (e.g. tcp/127.0.0.1:7447)")
    if mode == "router" and not listen_list:
        raise SessionError("a router needs at least one listen endpoint (e.g. tcp/127.0.0.1:7447)")
    if config_file is None:
        config = zenoh.Config()
    else:
        try:
            config = zenoh.Config.from_file(config_file)
        except (zenoh.ZError, OSError, ValueError) as exc:
            raise SessionError(f"zenoh config file {config_file!r} is not usable: {exc}") from exc
    config.insert_json5("mode", json.dumps(mode))
    config.insert_json5("connect/endpoints", json.dumps(connect_list))
    config.insert_json5("listen/endpoints", json.dumps(listen_list))
    config.insert_json5("scouting/multicast/enabled", "false")
    for priority in ("real_time", "interactive_high"):
        config.insert_json5(f"transport/link/tx/queue/size/{priority}", str(_STREAM_QUEUE_BATCHES))
    if mode == "router":
        config.insert_json5("scouting/delay", "0")  # nothing to scout; otherwise open() waits 500 ms
    return config


def open_session(
    *,
    connect: str | Sequence[str] = (),
    listen: str | Sequence[str] = (),
    mode: Mode = "client",
    config_file: str | None = None,
) -> zenoh.Session:
    """Open a Zenoh session (use it as a context manager, or ``close()`` it). Raises :class:`SessionError`."""
    config = session_config(mode=mode, connect=connect, listen=listen, config_file=config_file)
    try:
        return zenoh.open(config)
    except zenoh.ZError as exc:
        raise SessionError(f"cannot open a {mode} session (connect={connect!r}, listen={listen!r}): {exc}") from exc


def start_router(
    listen: str | Sequence[str] = DEFAULT_ROUTER_ENDPOINT, *, config_file: str | None = None
) -> zenoh.Session:
    """An embedded Zenoh router inside this process (the launcher's); other services connect to ``listen``."""
    return open_session(mode="router", listen=listen, config_file=config_file)


# -------------------------------------------------------------------------------------------- publishers


@dataclass(frozen=True, slots=True)
class QoS:
    """How a key's samples travel: express (no batching), congestion control, priority."""

    express: bool
    congestion_control: zenoh.CongestionControl
    priority: zenoh.Priority


# 1 kHz robot state and the guidance state: a newer sample supersedes an older one, so a full queue drops
# (the loop must never block on the network); express skips batching for latency.
STATE = QoS(express=True, congestion_control=zenoh.CongestionControl.DROP, priority=zenoh.Priority.INTERACTIVE_HIGH)
# 1 kHz commands to the arms (servo_jf, body/servo_cf, servo_cp): as STATE, at the highest priority.
SERVO = QoS(express=True, congestion_control=zenoh.CongestionControl.DROP, priority=zenoh.Priority.REAL_TIME)
# Rare messages that must arrive (state_command, operator commands, grasp taken, outcome, optimum).
EVENT = QoS(express=True, congestion_control=zenoh.CongestionControl.BLOCK, priority=zenoh.Priority.INTERACTIVE_LOW)
# Rare safety commands to an arm (CRTK hold, free): must arrive, and not behind the 1 kHz streams on a busy
# link (as EVENT's low priority would be: seen to add ~80 ms to a hold on a loaded machine).
SAFETY = QoS(express=True, congestion_control=zenoh.CongestionControl.BLOCK, priority=zenoh.Priority.REAL_TIME)
# Large, replaceable payloads (the cost map): batched, low priority, dropped under congestion.
BULK = QoS(express=False, congestion_control=zenoh.CongestionControl.DROP, priority=zenoh.Priority.DATA_LOW)


def _matching(status: Any) -> bool:
    return bool(getattr(status, "matching", status))  # zenoh 1.10 returns MatchingStatus where stubs say bool


class TypedPublisher(Generic[T]):
    """Publishes messages of one codec on one key. ``wait_for_subscribers`` waits on zenoh's matching event."""

    def __init__(self, session: zenoh.Session, key: str, codec: Codec[T], qos: QoS) -> None:
        self.key = key
        self.codec = codec
        self._publisher = session.declare_publisher(
            key,
            encoding=zenoh.Encoding(codec.encoding),
            express=qos.express,
            congestion_control=qos.congestion_control,
            priority=qos.priority,
        )
        self._matched = threading.Event()
        self._listener = self._publisher.declare_matching_listener(self._on_matching)
        if _matching(self._publisher.matching_status):
            self._matched.set()

    def _on_matching(self, status: Any) -> None:
        if _matching(status):
            self._matched.set()
        else:
            self._matched.clear()

    def put(self, message: T) -> None:
        self._publisher.put(self.codec.encode(message))

    def put_bytes(self, payload: bytes) -> None:
        """Publish raw bytes (replay of a recording, or tests of what subscribers refuse)."""
        self._publisher.put(payload)

    @property
    def has_subscribers(self) -> bool:
        return self._matched.is_set()

    def wait_for_subscribers(self, timeout_s: float) -> bool:
        """True once at least one subscriber matches this key (False after ``timeout_s``)."""
        return self._matched.wait(timeout_s)

    def close(self) -> None:
        self._listener.undeclare()
        self._publisher.undeclare()

    def __enter__(self) -> TypedPublisher[T]:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()


def declare_publisher(session: zenoh.Session, key: str, codec: Codec[T], *, qos: QoS = STATE) -> TypedPublisher[T]:
    return TypedPublisher(session, key, codec, qos)


# ------------------------------------------------------------------------------------------- subscribers


@dataclass(frozen=True, slots=True)
class Received(Generic[T]):
    """A decoded message, the concrete key it came on and when it arrived (local monotonic clock [s])."""

    key: str
    message: T
    arrival_s: float


class TypedSubscriber(Generic[T]):
    """Decodes every sample with ``codec``; rejected ones are counted and logged, never raised.

    By default zenoh-python runs the callback on a Python thread of its own, fed by zenoh's network
    thread through a channel: one thread hand-off per sample. ``direct=True`` runs it on the network
    thread itself (zenoh's ``Callback(indirect=False)``), which saves that hand-off for a 1 kHz stream; the
    callback must then be short and must never wait on the bus (no query, no blocking put), or it stalls
    every other sample of the session.
    """

    def __init__(
        self,
        session: zenoh.Session,
        key: str,
        codec: Codec[T],
        on_message: Callable[[Received[T]], None],
        counters: MessageCounters,
        *,
        direct: bool = False,
    ) -> None:
        self.key = key
        self.codec = codec
        self.counters = counters
        self._on_message = on_message
        handler = zenoh.handlers.Callback(self._on_sample, indirect=False) if direct else self._on_sample
        self._subscriber = session.declare_subscriber(key, handler)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        # Runs on a zenoh thread: whatever happens here must not propagate.
        arrival_s = time.monotonic()
        key = str(sample.key_expr)
        try:
            message = self.codec.decode(sample.payload.to_bytes(), key=key)
        except MessageRejected as exc:
            self.counters.reject(key, exc.reason)
            return
        except Exception as exc:  # a codec breaking its contract is a bug, but still no crash of zenoh's thread
            self.counters.reject(key, f"decoder raised {type(exc).__name__}: {exc}")
            return
        self.counters.accept(key)
        try:
            self._on_message(Received(key, message, arrival_s))
        except Exception as exc:
            self.counters.handler_error(key, exc)

    def close(self) -> None:
        self._subscriber.undeclare()

    def __enter__(self) -> TypedSubscriber[T]:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()


def declare_subscriber(
    session: zenoh.Session,
    key: str,
    codec: Codec[T],
    on_message: Callable[[Received[T]], None],
    *,
    counters: MessageCounters,
    direct: bool = False,
) -> TypedSubscriber[T]:
    """Subscribe to ``key`` (wildcards allowed) and call ``on_message`` with each accepted message.

    ``direct``: run the callback on zenoh's network thread (see :class:`TypedSubscriber`)."""
    return TypedSubscriber(session, key, codec, on_message, counters, direct=direct)


class Latest(Generic[T]):
    """The newest accepted message on a key, for a control loop that samples instead of queueing.

    Optionally marks a :class:`~app.bus.watchdog.FreshnessMonitor` on every arrival, so the loop can ask
    whether its input is stale with the same object that holds it.
    """

    def __init__(self, monitor: FreshnessMonitor | None = None) -> None:
        self.monitor = monitor
        self._lock = threading.Lock()
        self._latest: Received[T] | None = None
        self._arrived = threading.Event()
        self.subscriber: TypedSubscriber[T] | None = None

    def update(self, received: Received[T]) -> None:
        with self._lock:
            self._latest = received
        if self.monitor is not None:
            self.monitor.mark(received.arrival_s)
        self._arrived.set()

    def get(self) -> Received[T] | None:
        with self._lock:
            return self._latest

    def wait(self, timeout_s: float) -> Received[T] | None:
        """Wait for the first message (or return the newest at once); None after ``timeout_s``."""
        self._arrived.wait(timeout_s)
        return self.get()

    def close(self) -> None:
        if self.subscriber is not None:
            self.subscriber.close()


def declare_latest(
    session: zenoh.Session,
    key: str,
    codec: Codec[T],
    *,
    counters: MessageCounters,
    monitor: FreshnessMonitor | None = None,
) -> Latest[T]:
    latest: Latest[T] = Latest(monitor)
    latest.subscriber = declare_subscriber(session, key, codec, latest.update, counters=counters)
    return latest


# ------------------------------------------------------------------------------------------- liveliness


def declare_alive(session: zenoh.Session, keys: AppKeys, service: ServiceName) -> zenoh.LivelinessToken:
    """This process is ``service``: a token on ``needleguide/alive/<service>`` until the session closes."""
    return session.liveliness().declare_token(keys.alive(service))


def watch_alive(
    session: zenoh.Session,
    keys: AppKeys,
    on_change: Callable[[ServiceName, bool], None],
    *,
    history: bool = True,
) -> zenoh.Subscriber[None]:
    """Call ``on_change(service, alive)`` as tokens appear and vanish (``history``: report current ones first)."""

    def on_sample(sample: zenoh.Sample) -> None:
        try:
            service = keys.service_of_alive(str(sample.key_expr))
            on_change(service, sample.kind == zenoh.SampleKind.PUT)
        except Exception:
            _log.exception("liveliness callback for '%s' failed", sample.key_expr)

    return session.liveliness().declare_subscriber(keys.alive_all, on_sample, history=history)


# -------------------------------------------------------------------------------------------- config


_CONFIG = JsonCodec(Config)
_CONFIG_SET = JsonCodec(ConfigSet)
_CONFIG_ERROR = JsonCodec(ConfigError)
ConfigValues = dict[str, ConfigValue]


@dataclass
class ConfigHandlers:
    """The get and set queryables of one service's configuration; ``close()`` undeclares both."""

    get: zenoh.Queryable[None]
    set: zenoh.Queryable[None]

    def close(self) -> None:
        self.get.undeclare()
        self.set.undeclare()


def declare_config(
    session: zenoh.Session,
    keys: AppKeys,
    service: ServiceName,
    *,
    get_values: Callable[[], Mapping[str, ConfigValue]],
    set_values: Callable[[Mapping[str, ConfigValue]], Mapping[str, ConfigValue]],
    counters: MessageCounters,
) -> ConfigHandlers:
    """Serve ``needleguide/config/<service>/get|set``.

    ``set_values`` receives the requested values, validates them (raising a ValueError or NeedleGuideError with
    a message the operator can read), applies them and returns the whole configuration now. Any refusal
    goes back to the caller as a :class:`~app.bus.schemas.ConfigError` reply; nothing raises into zenoh.
    """
    get_key, set_key = keys.config_get(service), keys.config_set(service)

    def reply(query: zenoh.Query, key: str, values: Mapping[str, ConfigValue]) -> None:
        query.reply(key, _CONFIG.encode(Config(service=service, values=dict(values))))

    def refuse(query: zenoh.Query, reason: str) -> None:
        query.reply_err(_CONFIG_ERROR.encode(ConfigError(reason=reason[:500])))

    def serve(query: zenoh.Query, key: str, handle: Callable[[zenoh.Query], Mapping[str, ConfigValue]]) -> None:
        with query:
            try:
                values = handle(query)
            except MessageRejected as exc:
                counters.reject(key, exc.reason)
                refuse(query, exc.reason)
                return
            except ValueError as exc:  # includes NeedleGuideError subclasses of ValueError and pydantic's
                refuse(query, str(exc))
                return
            except Exception as exc:
                counters.handler_error(key, exc)
                refuse(query, f"internal error in {service}: {type(exc).__name__}")
                return
            counters.accept(key)
            try:
                reply(query, key, values)
            except Exception as exc:
                counters.handler_error(key, exc)
                refuse(query, f"{service} returned a configuration that is not valid: {type(exc).__name__}")

    def handle_set(query: zenoh.Query) -> Mapping[str, ConfigValue]:
        payload = query.payload.to_bytes() if query.payload is not None else b""
        return set_values(_CONFIG_SET.decode(payload, key=set_key).values)

    return ConfigHandlers(
        get=session.declare_queryable(get_key, lambda q: serve(q, get_key, lambda _: get_values())),
        set=session.declare_queryable(set_key, lambda q: serve(q, set_key, handle_set)),
    )


def wait_for_queryable(session: zenoh.Session, key: str, timeout_s: float) -> bool:
    """True once a queryable serving ``key`` is reachable (zenoh's matching event); False after ``timeout_s``.

    A queryable declared by another session becomes visible only after its declaration has travelled
    through the router; a query sent before that gets no reply.
    """
    matched = threading.Event()
    querier = session.declare_querier(key)
    try:
        listener = querier.declare_matching_listener(lambda status: matched.set() if _matching(status) else None)
        try:
            return matched.is_set() or _matching(querier.matching_status) or matched.wait(timeout_s)
        finally:
            listener.undeclare()
    finally:
        querier.undeclare()


def _query(session: zenoh.Session, key: str, payload: bytes | None, timeout_s: float) -> Config:
    replies = session.get(key, payload=payload, timeout=timeout_s)
    for reply in replies:
        if reply.ok is not None:
            return _CONFIG.decode(reply.ok.payload.to_bytes(), key=key)
        if reply.err is not None:
            raw = reply.err.payload.to_bytes()
            try:
                reason = _CONFIG_ERROR.decode(raw, key=key).reason
            except MessageRejected:
                reason = raw[:200].decode(errors="replace")
            raise RemoteError(key, reason)
    raise BusTimeout(key, timeout_s)


def get_config(session: zenoh.Session, keys: AppKeys, service: ServiceName, *, timeout_s: float = 2.0) -> Config:
    """Ask ``service`` for its configuration. Raises :class:`BusTimeout` if nobody answers."""
    return _query(session, keys.config_get(service), None, timeout_s)


def set_config(
    session: zenoh.Session,
    keys: AppKeys,
    service: ServiceName,
    values: Mapping[str, ConfigValue],
    *,
    timeout_s: float = 2.0,
) -> Config:
    """Change settings of ``service``; returns its whole configuration after the change.

    Raises :class:`RemoteError` with the service's reason if it refused, :class:`BusTimeout` if nobody answers.
    """
    payload = _CONFIG_SET.encode(ConfigSet(values=dict(values)))
    return _query(session, keys.config_set(service), payload, timeout_s)
