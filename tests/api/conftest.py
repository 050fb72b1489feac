"""The front door under a real uvicorn on a free loopback port, on a real Zenoh bus, with a real SQLite file."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest
import uvicorn

from app.api import ApiSettings, create_app, generate_tokens
from app.api.settings import Role
from app.bus.session import free_tcp_port, start_router, tcp_endpoint
from app.services.settings import Settings

START_TIMEOUT_S = 20.0


@dataclass
class FrontDoor:
    url: str
    api: ApiSettings
    tokens: dict[Role, str]

    def client(self, role: Role | None = None, *, headers: dict[str, str] | None = None) -> httpx.Client:
        auth = {"Authorization": f"Bearer {self.tokens[role]}"} if role else {}
        return httpx.Client(base_url=self.url, headers={**auth, **(headers or {})}, timeout=30.0, follow_redirects=True)

    @property
    def origin(self) -> str:
        return self.url


def api_settings(tmp_path: Path, **overrides: Any) -> ApiSettings:
    values: dict[str, Any] = {
        "tokens": generate_tokens(),
        "database_url": f"sqlite:///{tmp_path / 'records.sqlite3'}",
        "recordings_dir": tmp_path / "recordings",
        "port": free_tcp_port(),
    }
    values.update(overrides)
    return ApiSettings(**values)


@contextmanager
def serve(settings: Settings, api: ApiSettings) -> Iterator[FrontDoor]:
    """Run the front door of ``settings`` (its bus endpoint) under uvicorn until the block ends."""
    config = uvicorn.Config(create_app(settings, api), host="127.0.0.1", port=api.port, log_level="warning")
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, name="uvicorn", daemon=True)
    thread.start()
    deadline = time.monotonic() + START_TIMEOUT_S
    while not server.started:
        if not thread.is_alive() or time.monotonic() > deadline:
            raise RuntimeError("the front door did not start")
        time.sleep(0.01)
    tokens = {grant.role: token for token, grant in api.tokens.items()}
    try:
        yield FrontDoor(f"http://127.0.0.1:{api.port}", api, tokens)
    finally:
        server.should_exit = True
        thread.join(timeout=10.0)


@pytest.fixture(scope="module")
def bus_endpoint() -> Iterator[str]:
    """A bare Zenoh router: the front door's bus with no services on it."""
    endpoint = tcp_endpoint("127.0.0.1", free_tcp_port())
    router = start_router(endpoint)
    yield endpoint
    router.close()


@pytest.fixture(scope="module")
def door(bus_endpoint: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[FrontDoor]:
    """One front door on the bare bus for a module's tests (a high command rate: only the rate test is limited)."""
    tmp = tmp_path_factory.mktemp("door")
    (tmp / "recordings").mkdir()
    with serve(Settings(connect=bus_endpoint), api_settings(tmp, command_rate_per_s=1000.0, command_burst=1000)) as d:
        yield d
