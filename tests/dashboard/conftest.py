"""The dashboard in this process (to read its server-side state) on a real router."""

from __future__ import annotations

import threading
from collections.abc import Iterator

import pytest

from app.bus.session import free_tcp_port
from app.dashboard.service import Dashboard, main
from app.services.harness import HeadlessSystem
from app.services.settings import Settings
from tests.dashboard.support import wait_until, with_secret


@pytest.fixture(scope="module")
def live() -> Iterator[tuple[HeadlessSystem, Dashboard]]:
    """A router with no other service, and the dashboard in this process."""
    with HeadlessSystem(Settings(scenario="sh26-port", stale_periods=20), services=()) as system:
        ready: list[Dashboard] = []
        port = free_tcp_port()
        thread = threading.Thread(
            target=main,
            args=(with_secret(system.settings),),
            kwargs={"port": port, "on_ready": ready.append},
            daemon=True,
        )
        thread.start()
        system.wait_alive(["dashboard"], timeout_s=30.0)  # the liveliness token needleguide/alive/dashboard
        wait_until(lambda: bool(ready), 30.0, "dashboard ready")
        yield system, ready[0]
        ready[0].ctx.stop.set()
        thread.join(timeout=10.0)
        assert not thread.is_alive()
