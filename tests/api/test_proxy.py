"""The 3D view through the front door: a real viser server behind the real front door under uvicorn.

The browser side is a raw websocket client that sends what a page could (any header, any query); the
dashboard side is a bare ``viser.ViserServer`` behind the front-door gate (:func:`app.dashboard.gate.open_viser`)
whose connect callback records :func:`role_of` of each client, and, for the relay itself, a plain websocket echo
server that records the upgrade requests it gets.
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import pytest
import viser
from pydantic import SecretStr
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect
from websockets.sync.server import Server, ServerConnection, serve

from app.api.auth import COOKIE_NAME
from app.api.proxy import VIEW_CSP, sendable_close_code
from app.api.settings import Role as ApiRole
from app.bus.session import free_tcp_port
from app.dashboard.gate import Gate, open_viser
from app.dashboard.roles import ROLE_HEADER, SECRET_HEADER, USER_HEADER, Role, role_of
from app.services.settings import Settings
from tests.api.conftest import FrontDoor, api_settings
from tests.api.conftest import serve as serve_front_door
from tests.dashboard.support import FRONT_DOOR_SECRET
from tests.dashboard.wsclient import RawClient

VISER_INDEX = Path(viser.__file__).resolve().parent / "client" / "build" / "index.html"
SUBPROTOCOL = f"viser-v{viser.__version__}"


def wait_until(predicate: Callable[[], bool], timeout_s: float = 10.0, what: str = "condition") -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.01)


@dataclass
class Viewer:
    """A bare viser server and the role :func:`role_of` gave each client that connected."""

    server: viser.ViserServer
    port: int
    gate: Gate
    roles: dict[int, Role] = field(default_factory=dict)

    def new_role(self, before: set[int], timeout_s: float = 10.0) -> Role:
        wait_until(lambda: bool(set(self.roles) - before), timeout_s, "a client connected to viser")
        (client_id,) = set(self.roles) - before
        return self.roles[client_id]


@pytest.fixture(scope="module")
def viewer() -> Iterator[Viewer]:
    port = free_tcp_port()
    gate = Gate(FRONT_DOOR_SECRET)
    server = open_viser(gate, host="127.0.0.1", port=port, verbose=False)
    found = Viewer(server, port, gate)
    server.on_client_connect(lambda client: found.roles.__setitem__(client.client_id, role_of(client, gate)))
    server.scene.add_frame("/marker")
    yield found
    server.stop()


@pytest.fixture(scope="module")
def door(bus_endpoint: str, viewer: Viewer, tmp_path_factory: pytest.TempPathFactory) -> Iterator[FrontDoor]:
    tmp = tmp_path_factory.mktemp("proxy")
    settings = Settings(connect=bus_endpoint, dashboard_port=viewer.port, dashboard_secret=SecretStr(FRONT_DOOR_SECRET))
    with serve_front_door(settings, api_settings(tmp)) as d:
        yield d


def _port(door: FrontDoor) -> int:
    return door.api.port


def _bearer(door: FrontDoor, role: ApiRole) -> dict[str, str]:
    return {"Authorization": f"Bearer {door.tokens[role]}"}


def _handshake_status(url: str, *, origin: str | None, headers: dict[str, str] | None = None) -> int:
    """The HTTP status a websocket upgrade to ``url`` is refused with (101 if it is accepted)."""
    try:
        with connect(url, origin=origin, additional_headers=headers or {}, subprotocols=[SUBPROTOCOL]):  # type: ignore[arg-type, list-item]
            return 101
    except InvalidStatus as exc:
        return exc.response.status_code


# ---------------------------------------------------------------------------------------------- HTTP
def test_the_page_is_vizers_client_served_through_the_front_door(door: FrontDoor) -> None:
    with door.client("trainee") as client:
        page = client.get("/view/", headers={"Accept-Encoding": "identity"})
        zipped = client.get("/view/", headers={"Accept-Encoding": "gzip"})
        moved = client.get("/view", follow_redirects=False)
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    assert page.content == VISER_INDEX.read_bytes()  # viser's own single-file client, byte for byte
    assert page.headers["content-security-policy"] == VIEW_CSP  # not the strict CSP of the server-filled pages
    assert page.headers["x-frame-options"] == "DENY"
    assert zipped.headers["content-encoding"] == "gzip" and zipped.content == page.content  # passed through raw
    assert zipped.num_bytes_downloaded < len(page.content)  # it came compressed
    assert moved.status_code == 307 and moved.headers["location"] == "/view/"


def test_no_token_no_page_and_the_sign_in_link_sets_the_cookie(door: FrontDoor) -> None:
    with door.client() as anonymous:
        assert anonymous.get("/view/").status_code == 401
        assert anonymous.get("/view/", headers={"Authorization": "Bearer not-a-valid-token"}).status_code == 401
        assert anonymous.get(f"/view/?token=wrong{'x' * 20}", follow_redirects=False).status_code == 401
        signed = anonymous.get(f"/view/?token={door.tokens['observer']}&darkMode", follow_redirects=False)
        assert signed.status_code == 303 and signed.headers["location"] == "/view/?darkMode="
        assert f"{COOKIE_NAME}={door.tokens['observer']}" in signed.headers["set-cookie"]
        assert "HttpOnly" in signed.headers["set-cookie"] and "SameSite=strict" in signed.headers["set-cookie"]
        with door.client() as browser:
            browser.cookies.set(COOKIE_NAME, door.tokens["observer"])
            assert browser.get("/view/").content == VISER_INDEX.read_bytes()


def test_nothing_outside_vizers_client_files(door: FrontDoor) -> None:
    with door.client("supervisor") as client:
        above = client.get("/view/%2e%2e/%2e%2e/pyproject.toml")
        missing = client.get("/view/no-such-file.js")
    assert above.status_code == 404 and above.json()["detail"] == "no such view"  # refused here, not upstream
    assert missing.status_code == 404 and missing.content == b""  # viser's own (empty) answer, passed through


def test_the_landing_page_links_each_role_to_the_view(door: FrontDoor) -> None:
    for role in ("trainee", "supervisor", "observer"):
        with door.client(role) as client:  # type: ignore[arg-type]
            assert 'href="/view/"' in client.get("/").text


# ---------------------------------------------------------------------------------------------- websocket
@pytest.mark.parametrize("role", ["trainee", "supervisor", "observer"])
def test_the_dashboard_sees_the_role_of_the_token(door: FrontDoor, viewer: Viewer, role: ApiRole) -> None:
    before = set(viewer.roles)
    with RawClient(_port(door), path="/view", origin=door.origin, headers=_bearer(door, role)) as client:
        assert viewer.new_role(before) == Role(role)  # the camera message went through to viser
        wait_until(lambda: client.received > 0, 10.0, "viser's messages relayed to the browser")
        assert client.ws.subprotocol == SUBPROTOCOL


def test_a_browser_signed_in_by_cookie_connects_as_its_page_does(door: FrontDoor, viewer: Viewer) -> None:
    before = set(viewer.roles)
    cookie = {"Cookie": f"{COOKIE_NAME}={door.tokens['trainee']}"}
    with RawClient(_port(door), path="/view", origin=door.origin, headers=cookie):  # the page /view/ -> ws /view
        assert viewer.new_role(before) is Role.TRAINEE


@pytest.mark.parametrize("role", ["observer", "trainee"])
def test_a_role_the_browser_claims_is_ignored(door: FrontDoor, viewer: Viewer, role: ApiRole) -> None:
    before = set(viewer.roles)
    spoofed = {**_bearer(door, role), ROLE_HEADER: "supervisor"}
    with RawClient(_port(door), path="/view", query="?role=supervisor", origin=door.origin, headers=spoofed):
        assert viewer.new_role(before) == Role(role)


def test_the_front_door_keeps_serving_while_views_are_open(door: FrontDoor, viewer: Viewer) -> None:
    before = set(viewer.roles)
    clients = [
        RawClient(_port(door), path="/view", origin=door.origin, headers=_bearer(door, "observer")) for _ in range(3)
    ]
    try:
        wait_until(lambda: len(set(viewer.roles) - before) == 3, 10.0, "three viewers")
        with door.client() as client:
            assert client.get("/api/v1/health").status_code == 200
        viewer.server.scene.add_icosphere("/late", radius=0.01)  # a new scene message reaches every viewer
        counts = [c.received for c in clients]
        wait_until(lambda: all(c.received > n for c, n in zip(clients, counts, strict=True)), 10.0, "relayed")
    finally:
        for c in clients:
            c.close()
    wait_until(lambda: len(viewer.server.get_clients()) == 0, 10.0, "viser saw the browsers go")


def test_the_dashboard_admits_no_one_but_the_front_door(door: FrontDoor, viewer: Viewer) -> None:
    before, refused = set(viewer.roles), viewer.gate.refused
    url = f"ws://127.0.0.1:{viewer.port}/?role=supervisor"
    assert _handshake_status(url, origin="http://evil.example", headers={ROLE_HEADER: "supervisor"}) == 403
    assert _handshake_status(url, origin=None, headers={SECRET_HEADER: "x" * 43}) == 403
    assert httpx.get(f"http://127.0.0.1:{viewer.port}/", trust_env=False).status_code == 403
    assert viewer.gate.refused == refused + 3 and set(viewer.roles) == before  # no client ever connected


def test_a_front_door_without_the_dashboards_secret_is_told_so(
    bus_endpoint: str, viewer: Viewer, tmp_path: Path
) -> None:
    settings = Settings(connect=bus_endpoint, dashboard_port=viewer.port, dashboard_secret=SecretStr("w" * 43))
    with serve_front_door(settings, api_settings(tmp_path)) as wrong:
        url = f"ws://127.0.0.1:{_port(wrong)}/view"
        before = set(viewer.roles)
        try:
            with connect(url, origin=wrong.origin, additional_headers=_bearer(wrong, "supervisor")):  # type: ignore[arg-type]
                raise AssertionError("the upgrade was accepted")
        except InvalidStatus as exc:
            assert exc.response.status_code == 502
            assert b"NEEDLEGUIDE_DASHBOARD_SECRET" in (exc.response.body or b"")
        with wrong.client("supervisor") as client:
            assert client.get("/view/").status_code == 403  # the dashboard's refusal, passed through
    assert set(viewer.roles) == before


# ---------------------------------------------------------------------------------------------- the relay
@dataclass
class Echo:
    """A websocket server that echoes frames, closes on ``close <code>``, and records the upgrade requests."""

    port: int
    server: Server
    requests: list[tuple[str, dict[str, str], list[str]]] = field(default_factory=list)
    closed_by_peer: list[int | None] = field(default_factory=list)


@pytest.fixture(scope="module")
def echo() -> Iterator[Echo]:
    found: list[Echo] = []

    def handler(ws: ServerConnection) -> None:
        assert ws.request is not None
        found[0].requests.append((ws.request.path, dict(ws.request.headers.raw_items()), [ws.subprotocol or ""]))
        try:
            for message in ws:
                if isinstance(message, str) and message.startswith("close "):
                    ws.close(int(message.split()[1]), "asked to")
                    return
                ws.send(message)
        except ConnectionClosed:
            pass
        found[0].closed_by_peer.append(ws.close_code)

    port = free_tcp_port()
    server = serve(handler, "127.0.0.1", port, subprotocols=[SUBPROTOCOL], max_size=None)  # type: ignore[list-item]
    found.append(Echo(port, server))
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield found[0]
    server.shutdown()
    thread.join(timeout=5.0)


@pytest.fixture(scope="module")
def echo_door(bus_endpoint: str, echo: Echo, tmp_path_factory: pytest.TempPathFactory) -> Iterator[FrontDoor]:
    tmp = tmp_path_factory.mktemp("echo")
    settings = Settings(connect=bus_endpoint, dashboard_port=echo.port, dashboard_secret=SecretStr(FRONT_DOOR_SECRET))
    with serve_front_door(settings, api_settings(tmp)) as d:
        yield d


def _echo_client(door: FrontDoor, *, path: str = "/view", headers: dict[str, str] | None = None) -> Any:
    return connect(
        f"ws://127.0.0.1:{_port(door)}{path}",
        origin=door.origin,  # type: ignore[arg-type]
        additional_headers={"Cookie": f"{COOKIE_NAME}={door.tokens['trainee']}", **(headers or {})},
        subprotocols=[SUBPROTOCOL],  # type: ignore[list-item]
        max_size=None,
    )


def test_refused_before_the_upgrade_and_never_upstream(echo_door: FrontDoor, echo: Echo) -> None:
    url = f"ws://127.0.0.1:{_port(echo_door)}/view"
    upstream_before = len(echo.requests)
    trainee = _bearer(echo_door, "trainee")
    origin = echo_door.origin
    assert _handshake_status(url, origin=origin) == 401  # no token
    assert _handshake_status(url, origin=origin, headers={"Authorization": "Bearer " + "x" * 43}) == 401
    assert _handshake_status(url + "?token=" + "y" * 43, origin=origin) == 401
    assert _handshake_status(url, origin="http://evil.example", headers=trainee) == 403  # a foreign page
    assert _handshake_status(url, origin=f"http://127.0.0.1:{_port(echo_door) + 1}", headers=trainee) == 403
    assert _handshake_status(url, origin=None, headers=trainee) == 403  # no Origin: not a browser of ours
    assert len(echo.requests) == upstream_before  # none of them reached the dashboard
    assert _handshake_status(url + "/", origin=origin, headers=trainee) == 101  # control: this one is fine
    # The echo server records a request in its connection handler, which runs after the handshake.
    wait_until(lambda: len(echo.requests) == upstream_before + 1, 10.0, "the control upgrade upstream")
    assert len(echo.requests) == upstream_before + 1


def test_frames_both_ways_and_only_the_role_goes_upstream(echo_door: FrontDoor, echo: Echo) -> None:
    spoof = {
        ROLE_HEADER: "supervisor",
        USER_HEADER: "mallory",
        "Authorization": f"Bearer {echo_door.tokens['trainee']}",
    }
    with _echo_client(echo_door, path="/view/sub/path?role=supervisor&darkMode", headers=spoof) as ws:
        big = bytes(range(256)) * 8192  # 2 MiB binary frame
        ws.send(big)
        assert ws.recv() == big
        ws.send("text frame ✓")
        assert ws.recv() == "text frame ✓"
        assert ws.subprotocol == SUBPROTOCOL
    path, headers, subprotocols = echo.requests[-1]
    lowered = {k.lower(): v for k, v in headers.items()}
    assert path == "/sub/path"  # no query reaches the dashboard: no role= (and a token= is a 401 here)
    assert lowered[ROLE_HEADER.lower()] == "trainee"  # from the token (the cookie), not the browser's header
    assert sum(1 for k in headers if k.lower() == ROLE_HEADER.lower()) == 1
    assert [v for k, v in headers.items() if k.lower() == USER_HEADER.lower()] == [
        echo_door.api.tokens[echo_door.tokens["trainee"]].user
    ]  # the token's user, once; the browser's claim ("mallory") never goes upstream
    assert "cookie" not in lowered and "authorization" not in lowered and "origin" not in lowered
    assert [v for k, v in headers.items() if k.lower() == SECRET_HEADER.lower()] == [FRONT_DOOR_SECRET]
    assert subprotocols == [SUBPROTOCOL]


def test_vizers_own_refusal_of_a_client_without_its_subprotocol_is_relayed(door: FrontDoor) -> None:
    with connect(
        f"ws://127.0.0.1:{_port(door)}/view",
        origin=door.origin,  # type: ignore[arg-type]
        additional_headers={"Cookie": f"{COOKIE_NAME}={door.tokens['observer']}"},
    ) as ws:  # offers no subprotocol (an empty offer must not become an invalid empty header upstream)
        assert ws.subprotocol is None
        with pytest.raises(ConnectionClosed):
            ws.recv(timeout=10.0)
    assert ws.close_code == 1002 and "Version mismatch" in (ws.close_reason or "")  # viser's close, relayed


def test_a_close_on_either_side_closes_the_other(echo_door: FrontDoor, echo: Echo) -> None:
    with _echo_client(echo_door) as ws:
        ws.send("close 4001")
        with pytest.raises(ConnectionClosed):
            ws.recv(timeout=10.0)
        assert ws.close_code == 4001 and ws.close_reason == "asked to"  # the dashboard's code, relayed
    closed = len(echo.closed_by_peer)
    ws = _echo_client(echo_door)
    ws.send(b"x")
    assert ws.recv() == b"x"
    ws.close(4002, "browser leaves")
    wait_until(lambda: len(echo.closed_by_peer) > closed, 10.0, "the dashboard side closed")
    assert echo.closed_by_peer[-1] == 4002  # the browser's code, relayed


@pytest.mark.parametrize(
    ("received", "sent"),
    [(1000, 1000), (1002, 1002), (1011, 1011), (4001, 4001), (None, 1014), (1006, 1014), (1005, 1000), (1015, 1000),
     (999, 1000), (2000, 1000), (5000, 1000)],
)  # fmt: skip
def test_close_codes_that_may_not_go_on_the_wire_are_replaced(received: int | None, sent: int) -> None:
    assert sendable_close_code(received, lost=1014) == sent


# ---------------------------------------------------------------------------------------------- dashboard down
def test_dashboard_down_is_a_502_not_a_500(bus_endpoint: str, tmp_path: Path) -> None:
    with socket.socket() as probe:  # a port nothing listens on: bound, never listening
        probe.bind(("127.0.0.1", 0))
        dead = probe.getsockname()[1]
        settings = Settings(connect=bus_endpoint, dashboard_port=dead)
        with serve_front_door(settings, api_settings(tmp_path)) as door:
            with door.client("trainee") as client:
                page = client.get("/view/")
            assert page.status_code == 502
            assert "not running" in page.json()["detail"] and str(dead) in page.json()["detail"]
            url = f"ws://127.0.0.1:{_port(door)}/view"
            assert _handshake_status(url, origin=door.origin, headers=_bearer(door, "trainee")) == 502
            assert _handshake_status(url, origin=door.origin) == 401  # the token is checked first


def test_a_dashboard_that_hangs_does_not_hang_the_front_door(bus_endpoint: str, tmp_path: Path) -> None:
    with socket.socket() as hung:  # takes connections and never answers
        hung.bind(("127.0.0.1", 0))
        hung.listen(8)
        hung.settimeout(30.0)
        settings = Settings(connect=bus_endpoint, dashboard_port=hung.getsockname()[1])
        api = api_settings(tmp_path, dashboard_timeout_s=5.0)
        with serve_front_door(settings, api) as door:
            answer: list[httpx.Response] = []
            with door.client("trainee") as slow:
                pending = threading.Thread(target=lambda: answer.append(slow.get("/view/")), daemon=True)
                pending.start()
                connection, _ = hung.accept()  # the proxied request is now waiting on the dashboard
                with connection, door.client("observer") as other:
                    assert other.get("/api/v1/health").status_code == 200  # the event loop is free
                    assert other.get("/").status_code == 200
                    assert not answer, "the hung request must still be waiting on the dashboard"
                    pending.join(timeout=60.0)
            assert answer and answer[0].status_code == 504
            assert "did not answer in 5 s" in answer[0].json()["detail"]
