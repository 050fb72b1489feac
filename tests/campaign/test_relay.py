"""The impairment relay: bytes arrive intact and in order, no earlier than the delay, later when "lost"."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator

import pytest

from app.bus.session import free_tcp_port
from app.campaign.relay import FAST_RETRANSMIT_S
from app.campaign.rig import RelayProcess


@pytest.fixture
def echo_port() -> Iterator[int]:
    server = socket.create_server(("127.0.0.1", 0))
    port = server.getsockname()[1]

    def serve() -> None:
        while True:
            try:
                conn, _ = server.accept()
            except OSError:
                return
            threading.Thread(target=_echo, args=(conn,), daemon=True).start()

    threading.Thread(target=serve, daemon=True).start()
    yield port
    server.close()


def _echo(conn: socket.socket) -> None:
    with conn:
        while data := conn.recv(65536):
            conn.sendall(data)


def _round_trip(port: int, payload: bytes) -> tuple[bytes, float]:
    with socket.create_connection(("127.0.0.1", port), timeout=30.0) as sock:
        t0 = time.monotonic()
        sock.sendall(payload)
        got = b""
        while len(got) < len(payload):
            got += sock.recv(65536)
        return got, time.monotonic() - t0


def test_delay_is_applied_both_ways_and_bytes_stay_in_order(echo_port: int, tmp_path) -> None:  # type: ignore[no-untyped-def]
    relay = RelayProcess(free_tcp_port(), f"127.0.0.1:{echo_port}", tmp_path / "relay.log")
    try:
        relay.set(delay_ms=40.0, loss=0.0)
        payload = bytes(range(256)) * 64
        got, rtt = _round_trip(relay.port, payload)
        assert got == payload
        assert rtt >= 2 * 0.040  # a lower bound: a relay can be slower than asked, never faster
        relay.set(delay_ms=20.0, loss=1.0)  # every chunk "lost": a fast retransmit plus a round trip later
        got, rtt = _round_trip(relay.port, b"x" * 100)
        assert got == b"x" * 100
        assert rtt >= 2 * (0.020 + FAST_RETRANSMIT_S + 2 * 0.020)
    finally:
        relay.stop()
