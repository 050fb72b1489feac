"""``needleguide bench first-start``: the seconds from ``needleguide up`` to the first optimum on the state API.

Runs ``needleguide up`` as a child process on its embedded defaults (fresh tokens, printed sign-in links), on
free ports and a database of its own, reads the observer's sign-in link from what it prints, and polls
``GET /api/v1/state`` until ``optimum`` is set; then stops the system with SIGINT, as Ctrl-C does. Each line the
launcher prints is timed too, so the figure splits into the kernel step and the services' own start.

With ``cold`` the numba cache of the kernels (``*.nbi``, ``*.nbc`` in the package's ``__pycache__`` folders, or
under ``NUMBA_CACHE_DIR``) is deleted first, as on a fresh checkout; every other process using this source
tree then compiles its kernels again too.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import httpx

from app.bus.session import free_tcp_port, tcp_endpoint
from app.errors import NeedleGuideError

__all__ = ["FirstStartTimeout", "clear_kernel_cache", "measure_first_start"]

POLL_S = 0.2  # between two reads of the state API [s]
STOP_TIMEOUT_S = 30.0  # for the launcher to stop its services after SIGINT [s]
_SIGN_IN = re.compile(r"sign in as observer: (http://127\.0\.0\.1:\d+)/\?token=(\S+)")


class FirstStartTimeout(NeedleGuideError):
    """No optimum reached the state API within the time allowed."""


def clear_kernel_cache() -> int:
    """Delete numba's cache files of the app package (or under ``NUMBA_CACHE_DIR``); how many were deleted."""
    roots = [Path(__file__).resolve().parents[1]]
    if cache_dir := os.environ.get("NUMBA_CACHE_DIR"):
        roots = [Path(cache_dir)]
    removed = 0
    for root in roots:
        for pattern in ("*.nbi", "*.nbc"):
            for path in root.rglob(pattern):
                path.unlink(missing_ok=True)
                removed += 1
    return removed


class _Lines:
    """The child's stdout, each line with the seconds since ``start`` at which it arrived."""

    def __init__(self, stream: Any, start: float) -> None:
        self.start = start
        self.lines: list[tuple[float, str]] = []
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._read, args=(stream,), daemon=True)
        self._thread.start()

    def _read(self, stream: Any) -> None:
        for line in stream:
            with self._lock:
                self.lines.append((round(time.monotonic() - self.start, 2), line.rstrip()))

    def first(self, pattern: re.Pattern[str] | str) -> tuple[float, re.Match[str]] | None:
        with self._lock:
            for at, line in self.lines:
                if match := re.search(pattern, line):
                    return at, match
        return None


def _optimum_seen(client: httpx.Client, base: str, token: str) -> bool:
    try:
        response = client.get(f"{base}/api/v1/state", headers={"Authorization": f"Bearer {token}"})
    except httpx.HTTPError:
        return False  # not listening yet
    return response.status_code == 200 and response.json().get("optimum") is not None


def _stop(proc: subprocess.Popen[str]) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def measure_first_start(*, cold: bool = False, timeout_s: float = 600.0) -> dict[str, Any]:
    """Start ``needleguide up``, time its first optimum on the state API, stop it; the figures as a dict."""
    removed = clear_kernel_cache() if cold else 0
    with tempfile.TemporaryDirectory(prefix="needleguide-first-start-") as tmp:
        env = {
            **os.environ,
            "NEEDLEGUIDE_API_PORT": str(free_tcp_port()),
            "NEEDLEGUIDE_DASHBOARD_PORT": str(free_tcp_port()),
            "NEEDLEGUIDE_API_DATABASE_URL": f"sqlite:///{Path(tmp) / 'records.sqlite3'}",
            "NEEDLEGUIDE_API_RECORDINGS_DIR": str(Path(tmp) / "recordings"),
        }
        env.pop("NEEDLEGUIDE_API_TOKENS", None)  # the embedded default: fresh tokens and printed links
        listen = tcp_endpoint("127.0.0.1", free_tcp_port())
        command = [sys.executable, "-m", "app.cli", "up", "--listen", listen]
        start = time.monotonic()
        proc = subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        lines = _Lines(proc.stdout, start)
        try:
            first_optimum_s = _wait_for_optimum(proc, lines, start, timeout_s)
        finally:
            _stop(proc)
    kernels = lines.first(r"kernels ready in|kernels: compiled")
    front_door = lines.first(r"front door: ")
    return {
        "cold": cold,
        "cache_files_removed": removed,
        "seconds_to_first_optimum": round(first_optimum_s, 2),
        "seconds_to_kernels_ready": None if kernels is None else kernels[0],
        "seconds_to_front_door": None if front_door is None else front_door[0],
        "launcher_output": [f"{at:7.2f} s  {line}" for at, line in lines.lines],
    }


def _wait_for_optimum(proc: subprocess.Popen[str], lines: _Lines, start: float, timeout_s: float) -> float:
    """Seconds from ``start`` to the first state with an optimum (:class:`FirstStartTimeout` after ``timeout_s``)."""
    deadline = start + timeout_s
    with httpx.Client(timeout=5.0) as client:
        while time.monotonic() < deadline:
            if proc.poll() is not None:
                raise FirstStartTimeout(f"needleguide up exited with code {proc.returncode} before an optimum")
            found = lines.first(_SIGN_IN)
            if found is not None and _optimum_seen(client, found[1].group(1), found[1].group(2)):
                return time.monotonic() - start
            time.sleep(POLL_S)
    raise FirstStartTimeout(f"no optimum on the state API within {timeout_s:.0f} s of needleguide up")
