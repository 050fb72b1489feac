"""One permission table, two interfaces: every action of :mod:`app.permissions` for every role, through the REST
API and through the 3D dashboard, both reached through the real front door.

The system: a router, the dashboard (in this process, to read its panels) behind its front-door gate, and the
front door under uvicorn on the same bus, with no other service. A REST request the role may make is never
401/403 (with no service on the bus it may well be 503); one it may not is 403 with the table's own words. On
the dashboard a raw websocket client, connected through ``/view`` with the role's token, uses each control as a
page could (a disabled input is sent anyway): what the role may do reaches the bus, what it may not is refused
on the server, or its control is not there at all.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import pytest
from pydantic import SecretStr

from app.bus.session import free_tcp_port
from app.dashboard.driving import GIZMO_NAMES
from app.dashboard.hand import wxyz_from_transform
from app.dashboard.service import Dashboard, main
from app.permissions import ACTIONS, Action, Role, check_permission, may
from app.permissions import PermissionRefused as Refused
from app.services.harness import HeadlessSystem
from app.services.settings import Settings
from tests.api.conftest import FrontDoor, api_settings, serve
from tests.dashboard.support import FRONT_DOOR_SECRET, Inbox, new_panel, wait_until
from tests.dashboard.wsclient import RawClient

GAINS = {"mass": [1.5] * 6, "stiffness": [100.0] * 3 + [1.0] * 3, "damping": [20.0] * 3 + [0.2] * 3}
# action -> (method, path, JSON body) on the REST API; None: the REST API offers no such action
REST: dict[Action, tuple[str, str, object] | None] = {
    "view": ("GET", "/api/v1/state", None),
    "drive": None,  # the simulated hand is the dashboard's (a real master is a person's)
    "move_needle": None,
    "guidance_enable": None,
    "accept_grasp": ("POST", "/api/v1/grasp/accept", None),
    "run_stitch": ("POST", "/api/v1/stitch/run", None),
    "reset": None,
    "record_attempt": ("POST", "/api/v1/sessions/attempts", {}),
    "set_gains": ("PUT", "/api/v1/gains", GAINS),
    "set_scenario": ("PUT", "/api/v1/scenarios/current", {"name": "sh26-port"}),
    "configure": None,
}
SETTLE_S = 1.0  # what a refused control would have published has arrived by now (loopback p99 < 1 ms)


class RawCodec:
    """The bytes of any message on a key: these tests ask only whether something was published."""

    type_name = "raw"
    max_bytes = 1 << 20
    encoding = "application/json"

    def encode(self, message: bytes) -> bytes:
        return message

    def decode(self, payload: bytes, *, key: str) -> bytes:
        return payload


# what the dashboard publishes for each of its controls
COMMAND_KEYS = ("guidance_enable", "accept_grasp", "run_stitch", "reset", "gains", "scenario", "needle_nudge")


@dataclass
class Walk:
    system: HeadlessSystem
    dash: Dashboard
    door: FrontDoor
    inboxes: dict[str, Inbox[bytes]]


def _open_inboxes(system: HeadlessSystem) -> dict[str, Inbox[bytes]]:
    """An inbox on every key the dashboard's controls publish on, each known to be subscribed at the router
    (a probe put from this session came back), so nothing the walk publishes is missed."""
    from app.bus.session import EVENT, declare_publisher, open_session

    keys = [str(system.keys.app.command(name)) for name in COMMAND_KEYS] + [str(system.keys.app.sim_hand)]
    inboxes = {key: Inbox(system, key, RawCodec()) for key in keys}
    other = open_session(connect=system.endpoint)  # through the router, as the dashboard's messages come
    try:
        for key, inbox in inboxes.items():
            with declare_publisher(other, key, RawCodec(), qos=EVENT) as probe:  # type: ignore[arg-type]
                deadline = time.monotonic() + 10.0
                while not inbox.messages() and time.monotonic() < deadline:
                    probe.put(b"{}")  # not a valid command: a service that hears it refuses and counts it
                    time.sleep(0.05)
            assert inbox.messages(), f"the inbox on {key} never got its probe"
    finally:
        other.close()
    return inboxes


@pytest.fixture(scope="module")
def walk(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Walk]:
    settings = Settings(scenario="sh26-port", stale_periods=20, dashboard_secret=SecretStr(FRONT_DOOR_SECRET))
    with HeadlessSystem(settings, services=()) as system:
        ready: list[Dashboard] = []
        port = free_tcp_port()
        thread = threading.Thread(
            target=main, args=(system.settings,), kwargs={"port": port, "on_ready": ready.append}, daemon=True
        )
        thread.start()
        wait_until(lambda: bool(ready), 30.0, "dashboard ready")
        api = api_settings(tmp_path_factory.mktemp("walk"), confirm_timeout_s=0.5)
        inboxes = _open_inboxes(system)
        with serve(system.settings.model_copy(update={"dashboard_port": port}), api) as door:
            yield Walk(system, ready[0], door, inboxes)
        for inbox in inboxes.values():
            inbox.close()
        ready[0].ctx.stop.set()
        thread.join(timeout=10.0)


def test_the_walks_cover_every_action() -> None:
    assert set(REST) == set(ACTIONS) == set(DASHBOARD)


# ---------------------------------------------------------------------------------------------- REST
@pytest.mark.parametrize("role", list(Role))
def test_every_action_through_the_rest_api(walk: Walk, role: Role) -> None:
    with walk.door.client(role) as client:
        for action, request in REST.items():
            if request is None:
                continue
            method, path, body = request
            response = client.request(method, path, json=body, headers={"Origin": walk.door.origin})
            if may(role, action):
                assert response.status_code not in (401, 403), (role, action, response.text)
            else:
                assert response.status_code == 403, (role, action, response.text)
                with pytest.raises(Refused) as refused:
                    check_permission(role, action)
                assert response.json()["detail"] == str(refused.value)


# ---------------------------------------------------------------------------------------------- dashboard
@dataclass
class Connection:
    walk: Walk
    client: RawClient
    panel: Any

    def command(self, name: str) -> str:
        return str(self.walk.system.keys.app.command(name))

    def use(self, control: str, value: object = True) -> None:
        self.client.gui_update(self.panel.inputs[control]._impl.uuid, value=value)


def _published(conn: Connection, key: str, act: Callable[[], None]) -> bool:
    """Whether ``act`` put a message on ``key``; a refusal is shown on the connection's panel."""
    inbox = conn.walk.inboxes[key]
    sent, refused = len(inbox.messages()), conn.panel.refused + conn.walk.dash.handlers.refused
    act()
    deadline = time.monotonic() + SETTLE_S
    while time.monotonic() < deadline and len(inbox.messages()) == sent:
        if conn.panel.refused + conn.walk.dash.handlers.refused > refused:
            # The count goes up just before the panel shows the refusal: wait for its words.
            wait_until(lambda: "may not" in conn.panel.status.content, 10.0, "the refusal shown on the panel")
            return False
        time.sleep(0.01)
    return len(inbox.messages()) > sent


def _view(conn: Connection) -> bool:
    wait_until(lambda: conn.client.received > 0, 10.0, "the scene")
    return True


def _drive(conn: Connection) -> bool:
    entry = conn.walk.dash.drive.clients[conn.panel.client.client_id]
    if "let_go" not in conn.panel.inputs:  # not offered: no button, no hand gizmo, no jog keys
        assert "hand" not in entry.gizmos and entry.commands == {}
        return False
    assert "hand" in entry.gizmos and entry.commands
    return _published(conn, str(conn.walk.system.keys.app.sim_hand), lambda: conn.use("let_go"))


def _move_needle(conn: Connection) -> bool:
    entry = conn.walk.dash.drive.clients[conn.panel.client.client_id]
    if "needle" not in entry.gizmos:
        return False
    target = conn.walk.dash.drive.T_world_needle.copy()
    target[:3, 3] += [0.001, 0.0, 0.0]
    pose = {"position": tuple(target[:3, 3]), "wxyz": tuple(wxyz_from_transform(target))}
    owner = conn.panel.client.client_id

    def drag() -> None:
        conn.client.gizmo(GIZMO_NAMES["needle"], owner, phase="start")
        conn.client.gizmo(GIZMO_NAMES["needle"], owner, **pose)  # type: ignore[arg-type]
        conn.client.gizmo(GIZMO_NAMES["needle"], owner, phase="end")

    return _published(conn, conn.command("needle_nudge"), drag)


def _configure(conn: Connection) -> bool:
    """A changed force cap, applied: refused at once by role, else sent to the guidance (none is on this bus,
    so the outcome is its silence; what matters here is that it was tried)."""
    name = "setting:force_cap_N"
    refused = conn.panel.refused
    conn.use(name, float(conn.panel.inputs[name].value) * 0.9 or 1.0)
    conn.use("apply_settings")

    # Only Apply settings' own answer counts (it names the setting: "applying force_cap_N ...", then what the
    # services said): an earlier refusal's words may still be on the panel, and the viewer's loop may still be
    # busy with the scenario the previous probe asked for.
    def answered() -> bool:
        shown = conn.panel.status.content
        return conn.panel.refused > refused or ("force_cap_N" in shown and "may not" not in shown)

    wait_until(
        answered,
        60.0,
        f"an answer to Apply settings ({conn.panel.status.content!r})",
    )
    return conn.panel.refused == refused


def _button(command: str, control: str, value: object = True) -> Callable[[Connection], bool]:
    return lambda conn: _published(conn, conn.command(command), lambda: conn.use(control, value))


DASHBOARD: dict[Action, Callable[[Connection], bool] | None] = {
    "view": _view,
    "drive": _drive,
    "move_needle": _move_needle,
    "guidance_enable": _button("guidance_enable", "guidance"),
    "accept_grasp": _button("accept_grasp", "accept"),
    "run_stitch": _button("run_stitch", "run_stitch"),
    "reset": _button("reset", "reset"),
    "record_attempt": None,  # an accept starts the attempt of the page's user; the REST API ends it
    "set_gains": _button("gains", "apply_gains"),
    "set_scenario": _button("scenario", "scenario", "paper-exp1"),
    "configure": _configure,
}


@pytest.mark.parametrize("role", list(Role))
def test_every_action_through_the_dashboard_behind_the_front_door(walk: Walk, role: Role) -> None:
    dash, door = walk.dash, walk.door
    before = set(dash.panels)
    token = {"Authorization": f"Bearer {door.tokens[role]}"}
    with RawClient(door.api.port, path="/view", origin=door.origin, headers=token) as client:
        conn = Connection(walk, client, new_panel(dash, role, before))
        done = {action: probe(conn) for action, probe in DASHBOARD.items() if probe is not None}
    assert done == {action: may(role, action) for action in done}, role
    if role is Role.SUPERVISOR:  # put the scenario back for the next connection
        dash.handlers.set_scenario(Role.SUPERVISOR, "sh26-port")
        wait_until(lambda: dash.problem.scenario.name == "sh26-port", 10.0, "the scenario back")
