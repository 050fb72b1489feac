"""No browser can make the viser server open a public share link (a bare viser server, a raw websocket)."""

from __future__ import annotations

import logging
import time
from collections.abc import Iterator

import pytest
import viser

from app.bus.counters import MessageCounters
from app.bus.session import free_tcp_port
from app.dashboard.lockdown import SHARE_KEY, refuse_share_links
from tests.dashboard.wsclient import RawClient


@pytest.fixture
def locked() -> Iterator[tuple[viser.ViserServer, MessageCounters]]:
    server = viser.ViserServer(host="127.0.0.1", port=free_tcp_port(), verbose=False)
    counters = MessageCounters()
    refuse_share_links(server, counters, logging.getLogger("test.lockdown"))
    yield server, counters
    server.stop()


def test_share_request_from_a_client_is_refused_and_counted(locked: tuple[viser.ViserServer, MessageCounters]) -> None:
    server, counters = locked
    with RawClient(server.get_port()) as client:
        client._send({"type": "ShareUrlRequest"})
        deadline = time.monotonic() + 10.0
        while counters.get(SHARE_KEY).rejected == 0:
            assert time.monotonic() < deadline, "the share request was never handled"
            time.sleep(0.01)
    assert counters.get(SHARE_KEY).rejected == 1
    assert "share link" in (counters.get(SHARE_KEY).last_reason or "")
    assert server._share_tunnel is None  # no tunnel to the public relay was opened
