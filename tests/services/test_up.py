"""`needleguide up`: the main job on its embedded defaults prints where to go and serves the front door."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
import urllib.error
import urllib.request

from app.bus.session import free_tcp_port, tcp_endpoint


def _get(url: str, token: str | None = None) -> int:
    request = urllib.request.Request(url, headers={"Authorization": f"Bearer {token}"} if token else {})
    try:
        with urllib.request.urlopen(request, timeout=5) as response:
            return int(response.status)
    except urllib.error.HTTPError as exc:
        return exc.code
    except urllib.error.URLError:
        return 0  # not listening (yet)


def test_up_prints_sign_in_links_and_the_front_door_answers() -> None:
    port = free_tcp_port()
    env = {**os.environ, "NEEDLEGUIDE_API_PORT": str(port)}
    cmd = [sys.executable, "-m", "app.cli", "up", "--listen", tcp_endpoint("127.0.0.1", free_tcp_port())]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        links: dict[str, str] = {}
        assert proc.stdout is not None
        deadline = time.monotonic() + 60
        while len(links) < 3 and time.monotonic() < deadline:
            line = proc.stdout.readline()
            match = re.search(r"sign in as (\w+): (http://127\.0\.0\.1:\d+/\?token=\S+)", line)
            if match:
                links[match.group(1)] = match.group(2)
        assert set(links) == {"trainee", "supervisor", "observer"}
        tokens = {role: link.split("token=")[1] for role, link in links.items()}
        assert len(set(tokens.values())) == 3  # a fresh token per role
        base = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + 60
        while _get(f"{base}/api/v1/health") != 200 and time.monotonic() < deadline:
            time.sleep(0.2)
        assert _get(f"{base}/api/v1/health") == 200
        assert _get(f"{base}/api/v1/state") == 401
        assert _get(f"{base}/api/v1/state", tokens["observer"]) == 200
        assert _get(f"{base}/api/v1/state", "not-a-token") == 401
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=20)
    assert proc.returncode == 0
