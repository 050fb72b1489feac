"""Config queryables (get/set) and liveliness tokens over a real router."""

from __future__ import annotations

import threading
from collections.abc import Callable, Mapping

import pytest
import zenoh

from app.bus.counters import MessageCounters
from app.bus.errors import BusTimeout, RemoteError, SessionError
from app.bus.keys import AppKeys, ServiceName
from app.bus.schemas import ConfigValue
from app.bus.session import (
    declare_alive,
    declare_config,
    get_config,
    open_session,
    session_config,
    set_config,
    wait_for_queryable,
    watch_alive,
)
from tests.bus.conftest import EVENT_TIMEOUT_S, Collector

APP = AppKeys()


class GuidanceSettings:
    """What a service would hold: settings with one validated entry."""

    def __init__(self) -> None:
        self.values: dict[str, ConfigValue] = {"force_cap_N": 3.0, "enabled": False}

    def get(self) -> Mapping[str, ConfigValue]:
        return self.values

    def set(self, change: Mapping[str, ConfigValue]) -> Mapping[str, ConfigValue]:
        unknown = set(change) - set(self.values)
        if unknown:
            raise ValueError(f"unknown settings: {sorted(unknown)}")
        cap = change.get("force_cap_N", self.values["force_cap_N"])
        if not isinstance(cap, float) or not 0.0 < cap <= 5.0:
            raise ValueError("force_cap_N must be a float in (0, 5] N")
        self.values.update(change)
        return self.values


def test_config_get_and_set_round_trip(client_a: zenoh.Session, client_b: zenoh.Session) -> None:
    settings, counters = GuidanceSettings(), MessageCounters()
    handlers = declare_config(
        client_a, APP, "guidance", get_values=settings.get, set_values=settings.set, counters=counters
    )
    assert wait_for_queryable(client_b, APP.config_get("guidance"), EVENT_TIMEOUT_S)
    assert wait_for_queryable(client_b, APP.config_set("guidance"), EVENT_TIMEOUT_S)
    assert get_config(client_b, APP, "guidance").values == {"force_cap_N": 3.0, "enabled": False}
    after = set_config(client_b, APP, "guidance", {"force_cap_N": 2.5})
    assert after.service == "guidance" and after.values["force_cap_N"] == 2.5
    assert settings.values["force_cap_N"] == 2.5
    with pytest.raises(RemoteError, match=r"force_cap_N must be a float in \(0, 5\]"):
        set_config(client_b, APP, "guidance", {"force_cap_N": 50.0})
    with pytest.raises(RemoteError, match="unknown settings"):
        set_config(client_b, APP, "guidance", {"colour": "red"})
    assert settings.values["force_cap_N"] == 2.5
    handlers.close()


def test_malformed_set_is_refused_and_counted(client_a: zenoh.Session, client_b: zenoh.Session) -> None:
    settings, counters = GuidanceSettings(), MessageCounters()
    declare_config(client_a, APP, "guidance", get_values=settings.get, set_values=settings.set, counters=counters)
    assert wait_for_queryable(client_b, APP.config_set("guidance"), EVENT_TIMEOUT_S)
    assert wait_for_queryable(client_b, APP.config_get("guidance"), EVENT_TIMEOUT_S)
    replies = list(client_b.get(APP.config_set("guidance"), payload=b'{"v":1,"values":{"force_cap_N":NaN}}', timeout=2))
    assert len(replies) == 1 and replies[0].err is not None
    assert b"finite" in replies[0].err.payload.to_bytes()
    assert counters.get(APP.config_set("guidance")).rejected == 1
    assert get_config(client_b, APP, "guidance").values["force_cap_N"] == 3.0  # still serving


def test_nobody_answering_is_a_timeout(client_b: zenoh.Session) -> None:
    assert not wait_for_queryable(client_b, APP.config_get("optimiser"), 0.2)
    with pytest.raises(BusTimeout, match="optimiser"):
        get_config(client_b, APP, "optimiser", timeout_s=0.5)


def test_liveliness_token_appears_and_vanishes_with_its_session(
    connect: Callable[[], zenoh.Session], client_b: zenoh.Session
) -> None:
    events: Collector[tuple[ServiceName, bool]] = Collector()
    watcher = watch_alive(client_b, APP, lambda service, alive: events((service, alive)))
    service_session = connect()
    declare_alive(service_session, APP, "sim")
    assert events.wait_for(1)
    assert events.items[0] == ("sim", True)
    service_session.close()
    assert events.wait_for(2)
    assert events.items[1] == ("sim", False)
    watcher.undeclare()


def test_history_reports_tokens_declared_before_watching(client_a: zenoh.Session, client_b: zenoh.Session) -> None:
    token = declare_alive(client_a, APP, "optimiser")
    seen = threading.Event()
    watch_alive(client_b, APP, lambda service, alive: seen.set() if (service, alive) == ("optimiser", True) else None)
    assert seen.wait(EVENT_TIMEOUT_S)
    token.undeclare()


@pytest.mark.parametrize(
    ("kwargs", "why"),
    [
        ({"mode": "client"}, "connect endpoint"),
        ({"mode": "router"}, "listen endpoint"),
        ({"connect": "tcp/*:7447"}, "not explicit"),
        ({"connect": "127.0.0.1:7447"}, "not explicit"),
        ({"connect": "udp/127.0.0.1:7447"}, "not explicit"),
        ({"mode": "mesh", "connect": "tcp/127.0.0.1:7447"}, "mode"),
    ],
)
def test_sessions_need_explicit_endpoints(kwargs: dict[str, str], why: str) -> None:
    with pytest.raises(SessionError, match=why):
        open_session(**kwargs)  # type: ignore[arg-type]


def test_connecting_to_nothing_fails_fast() -> None:
    from app.bus.session import free_tcp_port, tcp_endpoint

    with pytest.raises(SessionError, match="cannot open"):
        open_session(connect=tcp_endpoint("127.0.0.1", free_tcp_port()))


def test_multicast_scouting_is_off() -> None:
    config = session_config(mode="peer", connect="tcp/127.0.0.1:7447")
    assert config.get_json("scouting/multicast/enabled") in (False, "false")
    assert config.get_json("listen/endpoints") in ([], "[]")
