"""The views in a real browser: Debian's headless Chromium, through the front door, against the running system.

The whole system runs as real processes (router, sim, optimiser, guidance, grasp, dashboard, api); the
browser signs in with each role's link and uses the pages as a person would. The bus is watched from the
test to see what the clicks did; the training records are read from the real SQLite file.
"""

from __future__ import annotations

import json
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from app.api.settings import generate_tokens
from app.bus.session import free_tcp_port
from app.services.harness import HeadlessSystem
from app.services.launcher import services_for
from app.services.settings import Settings
from tests.browser.conftest import artifacts_dir, screenshot

START_TIMEOUT_S = 180.0  # seven processes importing numpy, Pinocchio and numba on two loaded cores
PAGE_TIMEOUT_MS = 60_000


@dataclass
class RunningSystem:
    bus: HeadlessSystem
    url: str  # http://127.0.0.1:PORT
    tokens: dict[str, str]  # role -> token
    database: Path

    def link(self, role: str, path: str = "/") -> str:
        return f"{self.url}{path}?token={self.tokens[role]}"


def _wait_healthy(url: str, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            with urllib.request.urlopen(f"{url}/api/v1/health", timeout=2.0) as response:
                if response.status == 200:
                    return
        except (urllib.error.URLError, ConnectionError, TimeoutError):
            pass
        if time.monotonic() > deadline:
            raise AssertionError(f"the front door at {url} did not answer within {timeout_s} s")
        time.sleep(0.2)


@pytest.fixture(scope="module")
def system(tmp_path_factory: pytest.TempPathFactory) -> Iterator[RunningSystem]:
    tmp = tmp_path_factory.mktemp("browser")
    grants = generate_tokens()
    api_port = free_tcp_port()
    database = tmp / "records.sqlite3"
    env = {
        "NEEDLEGUIDE_API_TOKENS": json.dumps({token: grant.model_dump() for token, grant in grants.items()}),
        "NEEDLEGUIDE_API_PORT": str(api_port),
        "NEEDLEGUIDE_API_DATABASE_URL": f"sqlite:///{database}",
        "NEEDLEGUIDE_API_RECORDINGS_DIR": str(tmp / "recordings"),
    }
    settings = Settings(scenario="sh26-port", stale_periods=20, dashboard_port=free_tcp_port())
    bus = HeadlessSystem(settings, services=services_for(settings, headless=False), extra_env=env)
    try:
        bus.start(timeout_s=START_TIMEOUT_S)
        url = f"http://127.0.0.1:{api_port}"
        _wait_healthy(url, START_TIMEOUT_S)
        tokens: dict[str, str] = {grant.role: token for token, grant in grants.items()}
        yield RunningSystem(bus=bus, url=url, tokens=tokens, database=database)
    finally:
        bus.stop()


def _open_view(context: Any, system: RunningSystem, role: str) -> Any:
    """Sign in with ``role``'s link, follow the landing page's link to the 3D view, wait until it is live."""
    page = context.new_page()
    page.set_default_timeout(PAGE_TIMEOUT_MS)
    page.goto(system.link(role))
    assert page.url.rstrip("/") == system.url, "the sign-in link must land on the front page without the token"
    screenshot(page, f"landing-{role}")
    link = page.get_by_role("link", name="3D guidance view")
    assert link.get_attribute("href") == "/view/"
    # Software WebGL on a 2-core machine: half the pixel density keeps the page responsive (a viser option).
    page.goto(f"{system.url}/view/?fixedDpr=0.5")
    try:
        page.get_by_text(f"Role: {role}").wait_for()
    except Exception:
        screenshot(page, f"failed-{role}")
        (artifacts_dir() / f"failed-{role}.txt").write_text(page.inner_text("body"))
        raise
    page.get_by_text("H (eq. 8), low to high").wait_for()  # the cost map's legend: the map has arrived
    return page


def test_no_token_no_page(context: Any, system: RunningSystem) -> None:
    page = context.new_page()
    for path in ("/", "/view/", "/sessions"):
        response = page.goto(system.url + path)
        assert response is not None and response.status == 401, path
        assert "viser" not in page.content().lower()
    screenshot(page, "no-token")


def test_trainee_view_loads_through_the_front_door_with_the_cost_map(context: Any, system: RunningSystem) -> None:
    page = _open_view(context, system, "trainee")
    page.get_by_role("button", name="Accept grasp").wait_for()
    assert page.get_by_role("button", name="Accept grasp").is_enabled()
    # The heat map image of the cost map is in the panel.
    heat_map = page.get_by_role("img").filter(has_not_text="")
    assert heat_map.count() >= 1
    path = screenshot(page, "view-trainee")
    assert path.stat().st_size > 10_000
