"""Only the front door reaches the dashboard: without the run's secret, every request to the dashboard's own
port is refused at the handshake (HTTP 403), whatever its Origin, query or headers, and no scene is sent."""

from __future__ import annotations

import logging
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator

import httpx
import pytest
import viser
from pydantic import SecretStr
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from app.bus.counters import MessageCounters
from app.bus.session import free_tcp_port, start_router, tcp_endpoint
from app.dashboard.errors import DashboardError
from app.dashboard.gate import REFUSAL_TEXT, REFUSED_KEY, Gate, gate_for, open_viser
from app.dashboard.roles import ROLE_HEADER, SECRET_HEADER, Role, role_of
from app.dashboard.service import Dashboard
from app.services.harness import HeadlessSystem
from app.services.settings import Settings
from tests.dashboard.support import FRONT_DOOR_SECRET, as_front_door, new_panel, wait_until
from tests.dashboard.wsclient import RawClient

SUBPROTOCOL = f"viser-v{viser.__version__}"
EVIL = "http://evil.example"
# (query, headers) of upgrades a foreign page or a local process could send
FORGED = [
    ("", {}),
    ("?role=supervisor", {}),
    ("?role=supervisor", {ROLE_HEADER: "supervisor"}),
    ("", {ROLE_HEADER: "supervisor", "X-NeedleGuide-User": "mallory"}),
    ("?role=supervisor", {ROLE_HEADER: "supervisor", SECRET_HEADER: "x" * 43}),  # a guessed secret
    ("", {SECRET_HEADER: FRONT_DOOR_SECRET[:-1]}),  # all but the last character
]


def _refused_upgrade(port: int, query: str, headers: dict[str, str], origin: str | None = EVIL) -> InvalidStatus:
    with (
        pytest.raises(InvalidStatus) as refused,
        connect(
            f"ws://127.0.0.1:{port}/{query}",
            origin=origin,  # type: ignore[arg-type]
            additional_headers=headers,
            subprotocols=[SUBPROTOCOL],  # type: ignore[list-item]
            open_timeout=10.0,
        ),
    ):
        pass
    return refused.value


@pytest.mark.parametrize(("query", "headers"), FORGED)
def test_a_forged_upgrade_is_refused_at_the_handshake_and_gets_no_scene(
    live: tuple[HeadlessSystem, Dashboard], query: str, headers: dict[str, str]
) -> None:
    _, dash = live
    clients, refused = set(dash.panels), dash.gate.refused
    answer = _refused_upgrade(dash.port, query, headers).response
    assert answer.status_code == 403
    assert bytes(answer.body or b"") == REFUSAL_TEXT.encode()  # the refusal and nothing of the scene
    assert dash.gate.refused == refused + 1
    assert set(dash.panels) <= clients  # no connection was opened, so no client and no panel


def test_a_plain_get_is_refused_and_the_page_is_not_served(live: tuple[HeadlessSystem, Dashboard]) -> None:
    _, dash = live
    with httpx.Client(base_url=f"http://127.0.0.1:{dash.port}", trust_env=False) as client:
        bare = client.get("/")
        page = client.get("/index.html", headers={"Origin": EVIL, ROLE_HEADER: "supervisor"})
        admitted = client.get("/", headers={SECRET_HEADER: FRONT_DOOR_SECRET})
    assert bare.status_code == 403 and bare.text == REFUSAL_TEXT
    assert page.status_code == 403 and page.text == REFUSAL_TEXT
    assert admitted.status_code == 200 and "<html" in admitted.text.lower()  # viser's page, for the front door


def test_refusals_are_counted_with_what_was_asked(live: tuple[HeadlessSystem, Dashboard]) -> None:
    _, dash = live
    _refused_upgrade(dash.port, "?role=supervisor", {ROLE_HEADER: "supervisor"})
    reason = dash.ctx.counters.get(REFUSED_KEY).last_reason or ""
    assert "websocket upgrade" in reason and "'/?role=supervisor'" in reason and EVIL in reason


def test_a_raw_socket_gets_a_403_before_anything_else(live: tuple[HeadlessSystem, Dashboard]) -> None:
    """What a probe reads off the wire: the status line, headers, the refusal; no websocket frame."""
    _, dash = live
    request = (
        "GET /?role=supervisor HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
        f"Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\nOrigin: {EVIL}\r\n"
        f"Sec-WebSocket-Protocol: {SUBPROTOCOL}\r\n{ROLE_HEADER}: supervisor\r\n\r\n"
    )
    with socket.create_connection(("127.0.0.1", dash.port), timeout=10.0) as sock:
        sock.sendall(request.encode())
        received = b""
        while chunk := sock.recv(65536):
            received += chunk
    head, _, body = received.partition(b"\r\n\r\n")
    assert head.startswith(b"HTTP/1.1 403 ")
    assert body == REFUSAL_TEXT.encode()  # the server closed the connection after it: nothing else came


def test_with_the_secret_the_role_header_is_believed(live: tuple[HeadlessSystem, Dashboard]) -> None:
    _, dash = live
    before = set(dash.panels)
    with RawClient(dash.port, headers=as_front_door("supervisor"), query="?role=observer", origin=EVIL) as client:
        new_panel(dash, Role.SUPERVISOR, before)
        wait_until(lambda: client.received > 0, 10.0, "the scene")


# ---------------------------------------------------------------------------------------------- insecure dev
@pytest.fixture
def insecure() -> Iterator[tuple[viser.ViserServer, Gate, dict[int, Role]]]:
    gate = Gate.insecure_dev()
    server = open_viser(gate, host="127.0.0.1", port=free_tcp_port(), verbose=False)
    roles: dict[int, Role] = {}
    server.on_client_connect(lambda client: roles.__setitem__(client.client_id, role_of(client, gate)))
    yield server, gate, roles
    server.stop()


def test_insecure_dev_admits_without_the_secret_and_reads_the_query_role(
    insecure: tuple[viser.ViserServer, Gate, dict[int, Role]], caplog: pytest.LogCaptureFixture
) -> None:
    server, gate, roles = insecure
    with RawClient(server.get_port(), query="?role=supervisor"):
        wait_until(lambda: bool(roles), 10.0, "a client")
    assert list(roles.values()) == [Role.SUPERVISOR] and gate.refused == 0


def test_insecure_dev_warns(caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.WARNING, logger="app.dashboard.gate"):
        server = open_viser(Gate.insecure_dev(), host="127.0.0.1", port=free_tcp_port(), verbose=False)
        server.stop()
    assert any("INSECURE DEV MODE" in r.getMessage() for r in caplog.records)


def test_without_a_secret_the_dashboard_does_not_start_unless_insecure_dev() -> None:
    counters = MessageCounters()
    with pytest.raises(DashboardError, match=r"NEEDLEGUIDE_DASHBOARD_SECRET.*--insecure-dev"):
        gate_for(Settings(), counters)
    assert gate_for(Settings(), counters, insecure_dev=True).insecure
    gate = gate_for(Settings(dashboard_secret=SecretStr(FRONT_DOOR_SECRET)), counters)
    assert not gate.insecure and gate.admits({SECRET_HEADER: FRONT_DOOR_SECRET}) and not gate.admits({})
    with pytest.raises(DashboardError, match="at least 32"):
        Gate("short")


def test_the_gate_is_installed_on_the_listener() -> None:
    gate = Gate(FRONT_DOOR_SECRET)
    server = open_viser(gate, host="127.0.0.1", port=free_tcp_port(), verbose=False)
    try:
        assert gate.installed == 1
        assert httpx.get(f"http://127.0.0.1:{server.get_port()}/", trust_env=False).status_code == 403
    finally:
        server.stop()


# ---------------------------------------------------------------------------------------------- the command line
def _dashboard_process(endpoint: str, port: int, *flags: str) -> subprocess.Popen[str]:
    env = {**os.environ, "NEEDLEGUIDE_DASHBOARD_PORT": str(port)}
    env.pop("NEEDLEGUIDE_DASHBOARD_SECRET", None)
    command = [sys.executable, "-m", "app.cli", "service", "dashboard", "--connect", endpoint, *flags]
    return subprocess.Popen(command, env=env, stderr=subprocess.PIPE, text=True)


def test_the_command_line_insecure_dev_dashboard_warns_binds_loopback_and_admits_anyone() -> None:
    endpoint = tcp_endpoint("127.0.0.1", free_tcp_port())
    router = start_router(endpoint)
    port = free_tcp_port()
    proc = _dashboard_process(endpoint, port, "--insecure-dev")
    try:
        deadline = time.monotonic() + 120.0
        status = None
        while status is None and time.monotonic() < deadline and proc.poll() is None:
            try:
                status = httpx.get(f"http://127.0.0.1:{port}/", trust_env=False, timeout=2.0).status_code
            except httpx.HTTPError:
                time.sleep(0.2)
        assert status == 200  # no secret asked for
        other = _non_loopback_address()
        if other is not None:  # loopback only: the machine's other addresses are not listened on
            with socket.socket() as probe:
                assert probe.connect_ex((other, port)) != 0
    finally:
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=30)
        router.close()
    assert "--insecure-dev" in stderr and "WARNING" in stderr and "INSECURE DEV MODE" in stderr


def test_the_command_line_dashboard_without_a_secret_does_not_serve() -> None:
    endpoint = tcp_endpoint("127.0.0.1", free_tcp_port())
    router = start_router(endpoint)
    try:
        proc = _dashboard_process(endpoint, free_tcp_port())
        _, stderr = proc.communicate(timeout=120)
    finally:
        router.close()
    assert proc.returncode != 0 and "NEEDLEGUIDE_DASHBOARD_SECRET" in stderr


def test_insecure_dev_is_for_the_dashboard_only() -> None:
    from app.cli import main

    assert main(["service", "sim", "--insecure-dev"]) == 2


def _non_loopback_address() -> str | None:
    """An address of this machine that is not loopback (the one its default route would use), or None."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as udp:
        try:
            udp.connect(("10.255.255.255", 1))  # no packet is sent: this only picks the outgoing interface
        except OSError:
            return None
        address: str = udp.getsockname()[0]
    return None if address.startswith("127.") or address == "0.0.0.0" else address
