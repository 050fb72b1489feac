"""`needleguide up`: the main job on its embedded defaults starts all six services, prints where to go, and the
front door serves the API and, through its proxy, the live 3D dashboard with the role of the token."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import viser

from app.bus.session import free_tcp_port, tcp_endpoint
from app.services.launcher import HEADLESS_SERVICES, UI_SERVICES
from tests.dashboard.wsclient import RawClient

VISER_INDEX = Path(viser.__file__).resolve().parent / "client" / "build" / "index.html"
START_TIMEOUT_S = 120.0  # six processes (numba cache, Pinocchio, viser) on a loaded 2-core machine


def _get(url: str, token: str | None = None) -> tuple[int, bytes]:
    request = urllib.request.Request(url, headers={"Authorization": f"Bearer {token}"} if token else {})
    try:
        with urllib.request.urlopen(request, timeout=10) as response:
            return int(response.status), response.read()
    except urllib.error.HTTPError as exc:
        return exc.code, b""
    except urllib.error.URLError:
        return 0, b""  # not listening (yet)


def _until(predicate, timeout_s: float = START_TIMEOUT_S) -> bool:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.2)
    return False


def test_up_starts_everything_and_prints_the_front_door_and_sign_in_links(tmp_path: Path) -> None:
    port, dashboard_port = free_tcp_port(), free_tcp_port()
    env = {
        **os.environ,
        "NEEDLEGUIDE_API_PORT": str(port),
        "NEEDLEGUIDE_DASHBOARD_PORT": str(dashboard_port),
        "NEEDLEGUIDE_API_DATABASE_URL": f"sqlite:///{tmp_path / 'records.sqlite3'}",
    }
    env.pop("NEEDLEGUIDE_API_TOKENS", None)  # the embedded default: fresh tokens
    cmd = [sys.executable, "-m", "app.cli", "up", "--listen", tcp_endpoint("127.0.0.1", free_tcp_port())]
    log = tmp_path / "services.log"
    with log.open("w") as stderr:
        proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=stderr, text=True, cwd=tmp_path)
    try:
        links: dict[str, str] = {}
        started: set[str] = set()
        front_door: str | None = None
        kernels_before_services = False
        assert proc.stdout is not None
        deadline = time.monotonic() + START_TIMEOUT_S
        while len(links) < 3 and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            if re.search(r"\] (kernels ready in \d+ s|kernels: compiled, in numba's cache)$", line.rstrip()):
                kernels_before_services = not started  # compiled or found before any service was started
            if match := re.search(r"started (\w+) \(pid \d+\)", line):
                started.add(match.group(1))
            if match := re.search(r"front door: (http://\S+)", line):
                front_door = match.group(1)
            if match := re.search(r"sign in as (\w+): (http://127\.0\.0\.1:\d+/\?token=\S+)", line):
                links[match.group(1)] = match.group(2)
        assert started == set(HEADLESS_SERVICES + UI_SERVICES)  # sim, optimiser, guidance, grasp, dashboard, api
        assert kernels_before_services
        assert front_door == f"http://127.0.0.1:{port}/"
        assert set(links) == {"trainee", "supervisor", "observer"}
        assert all(link.startswith(front_door + "?token=") for link in links.values())
        tokens = {role: link.split("token=")[1] for role, link in links.items()}
        assert len(set(tokens.values())) == 3  # a fresh token per role
        base = f"http://127.0.0.1:{port}"
        assert _until(lambda: _get(f"{base}/api/v1/health")[0] == 200)
        assert _get(f"{base}/api/v1/state")[0] == 401
        assert _get(f"{base}/api/v1/state", tokens["observer"])[0] == 200
        assert _get(f"{base}/api/v1/state", "not-a-token")[0] == 401
        assert _get(f"{base}/view/")[0] == 401
        # The dashboard may still be starting (502 until it listens); then the page is viser's, via the front door.
        assert _until(lambda: _get(f"{base}/view/", tokens["trainee"])[0] == 200)
        assert _get(f"{base}/view/", tokens["trainee"])[1] == VISER_INDEX.read_bytes()
        trainee = {"Authorization": f"Bearer {tokens['trainee']}"}
        with RawClient(port, path="/view", origin=base, headers=trainee) as client:
            assert _until(lambda: "connected as trainee" in log.read_text(), 30.0), "the dashboard saw no trainee"
            assert _until(lambda: client.received > 0, 30.0)
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=30)
    assert proc.returncode == 0
