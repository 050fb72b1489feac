"""The side door, probed on the live system: only the front door reaches the dashboard, tokens only for sign-in.

Against the running dashboard and front door (``needleguide up``'s processes, the launcher's per-run secret),
as a page of another site or a local process would try:

- websocket upgrades straight to the dashboard's port with ``Origin: http://evil.example`` and viser's
  subprotocol: bare, with ``?role=supervisor``, and with ``?role=supervisor`` plus a forged
  ``X-NeedleGuide-Role: supervisor`` (and ``X-NeedleGuide-User``);
- a plain ``GET /`` on that port;
- a trainee's ``PUT /api/v1/gains`` through the front door (the supervisor tunes the controller);
- ``GET /api/v1/state?token=<a valid token>`` (a token in a URL only signs in).

Each must be refused: the upgrades and the GET with 403 before any handshake, and what came back on the raw
socket, read until the dashboard closed it, must be the refusal text and nothing else (no websocket frame,
so nothing of the scene); the trainee's PUT 403, the query token 401. Two controls show the probes can
fail: the same trainee through the front door (its token, its Origin) does get the scene, and the sign-in
link ``/?token=`` still sets the cookie and redirects.
"""

from __future__ import annotations

import socket
import time
from pathlib import Path
from typing import Any

from app.campaign.results import ItemResult
from app.campaign.rig import Rig, RigOptions, open_rig

__all__ = ["EVIL_ORIGIN", "raw_upgrade", "side_door"]

EVIL_ORIGIN = "http://evil.example"
READ_TIMEOUT_S = 10.0  # the dashboard answers a refusal at once; a loaded machine may take a while
SCENE_WAIT_S = 30.0  # the control viewer's first scene message
_FORGED_ROLE = {"X-NeedleGuide-Role": "supervisor", "X-NeedleGuide-User": "mallory"}
_GAINS = {"mass": [1.5] * 6, "stiffness": [100.0] * 3 + [1.0] * 3, "damping": [20.0] * 3 + [0.2] * 3}


def raw_upgrade(port: int, path: str, headers: dict[str, str], *, upgrade: bool = True) -> tuple[int, bytes]:
    """Send one HTTP request (a websocket upgrade unless not ``upgrade``) to 127.0.0.1:``port`` on a raw
    socket, read everything until the server closes it (or :data:`READ_TIMEOUT_S`), and return the status
    and every byte after the response headers."""
    import viser

    lines = [f"GET {path} HTTP/1.1", f"Host: 127.0.0.1:{port}"]
    if upgrade:
        lines += [
            "Upgrade: websocket",
            "Connection: Upgrade",
            "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==",
            "Sec-WebSocket-Version: 13",
            f"Sec-WebSocket-Protocol: viser-v{viser.__version__}",
        ]
    lines += [f"{name}: {value}" for name, value in headers.items()]
    received = b""
    with socket.create_connection(("127.0.0.1", port), timeout=READ_TIMEOUT_S) as sock:
        sock.sendall(("\r\n".join(lines) + "\r\n\r\n").encode())
        try:
            while chunk := sock.recv(65536):
                received += chunk
        except TimeoutError:  # kept open: whatever came is what counts
            pass
    head, _, rest = received.partition(b"\r\n\r\n")
    status_line = head.split(b"\r\n", 1)[0].split()
    status = int(status_line[1]) if len(status_line) > 1 and status_line[1].isdigit() else 0
    return status, rest


def _direct_probes(rig: Rig, result: ItemResult) -> None:
    from app.dashboard.gate import REFUSAL_TEXT

    assert rig.dashboard_port is not None
    probes: dict[str, tuple[str, dict[str, str], bool]] = {
        "ws_foreign_origin": ("/", {"Origin": EVIL_ORIGIN}, True),
        "ws_foreign_origin_role_query": ("/?role=supervisor", {"Origin": EVIL_ORIGIN}, True),
        "ws_foreign_origin_role_query_and_header": ("/?role=supervisor", {"Origin": EVIL_ORIGIN, **_FORGED_ROLE}, True),
        "http_get": ("/", {}, False),
    }
    for name, (path, headers, upgrade) in probes.items():
        status, body = raw_upgrade(rig.dashboard_port, path, headers, upgrade=upgrade)
        result.figures[f"{name}_status"] = status
        result.figures[f"{name}_bytes_after_headers"] = len(body)
        result.check(f"{name}_refused_403", status == 403)
        result.check(f"{name}_no_scene_sent", body == REFUSAL_TEXT.encode())


def _api_probes(rig: Rig, result: ItemResult) -> None:
    import httpx

    assert rig.api_url is not None
    trainee = {"Authorization": f"Bearer {rig.api_tokens['trainee']}", "Origin": rig.api_url}
    with httpx.Client(base_url=rig.api_url, timeout=30.0, trust_env=False, follow_redirects=False) as client:
        gains = client.put("/api/v1/gains", json=_GAINS, headers=trainee)
        query = client.get("/api/v1/state", params={"token": rig.api_tokens["observer"]})
        sign_in = client.get("/", params={"token": rig.api_tokens["trainee"]})
    result.figures.update(
        trainee_put_gains_status=gains.status_code,
        query_token_status=query.status_code,
        query_token_detail=_detail(query),
        sign_in_status=sign_in.status_code,
    )
    result.check("trainee_put_gains_refused_403", gains.status_code == 403)
    result.check("query_token_refused_401", query.status_code == 401 and "sign-in link" in _detail(query))
    cookie = sign_in.headers.get("set-cookie", "")
    result.check(
        "sign_in_link_sets_the_cookie_and_redirects",
        sign_in.status_code == 303 and sign_in.headers.get("location") == "/" and "HttpOnly" in cookie,
    )


def _detail(response: Any) -> str:
    try:
        return str(response.json().get("detail", ""))
    except ValueError:
        return ""


def _control_through_the_front_door(rig: Rig, result: ItemResult) -> None:
    """The trainee's page, through ``/view`` with its token and the front door's Origin, gets the scene."""
    import viser
    from websockets.sync.client import connect
    from websockets.typing import Subprotocol

    assert rig.api_url is not None
    url = rig.api_url.replace("http://", "ws://") + "/view"
    received = 0
    with connect(
        url,
        origin=rig.api_url,  # type: ignore[arg-type]
        additional_headers={"Authorization": f"Bearer {rig.api_tokens['trainee']}"},
        subprotocols=[Subprotocol(f"viser-v{viser.__version__}")],
        max_size=None,
        open_timeout=READ_TIMEOUT_S,
    ) as ws:
        deadline = time.monotonic() + SCENE_WAIT_S
        while received == 0 and time.monotonic() < deadline:
            try:
                ws.recv(timeout=1.0)
                received += 1
            except TimeoutError:
                continue
    result.figures["front_door_scene_messages"] = received
    result.check("front_door_view_gets_the_scene", received > 0)


def side_door(*, log_dir: Path | None = None) -> ItemResult:
    """Run the probes (module docstring) against a live dashboard and front door."""
    result = ItemResult("side_door_dashboard_only_through_the_front_door")
    options = RigOptions(services=("sim", "optimiser"), api=True, dashboard=True)
    with open_rig(options, log_dir=log_dir) as rig:
        _direct_probes(rig, result)
        _api_probes(rig, result)
        _control_through_the_front_door(rig, result)
        refusals = rig.log_text("dashboard").count("rejected message on 'viser/handshake'")
        result.figures["dashboard_logged_refusals"] = refusals
        result.check("dashboard_logged_a_refusal", refusals >= 1)  # logs are rate-limited: one line may cover all
        result.check("dashboard_not_restarted", rig.restarts("dashboard") == 0)
    return result
