"""Scripted websocket viewers of the 3D dashboard: connect as the viser page does, drain, leave (or vanish).

A :class:`Viewer` opens the websocket with viser's subprotocol and the run's dashboard secret (it stands
where the front door's proxy would; without the secret the dashboard refuses it at the handshake), sends the
first camera message (viser counts a client from then on) and drains whatever the server sends, counting
it. ``close()`` leaves politely (a websocket close frame); ``drop()`` vanishes: the TCP socket is reset
(SO_LINGER 0) with no close frame, as a browser tab that crashed or a laptop whose network went away.
"""

from __future__ import annotations

import socket
import struct
import threading
import time
from typing import Any

__all__ = ["Viewer"]

_CAMERA = {
    "type": "ViewerCameraMessage", "wxyz": (1.0, 0.0, 0.0, 0.0), "position": (0.0, -0.3, 0.3), "fov": 1.0,
    "near": 0.01, "far": 10.0, "image_height": 480, "image_width": 640, "look_at": (0.0, 0.0, 0.0),
    "up_direction": (0.0, 0.0, 1.0),
}  # fmt: skip


class Viewer:
    """One viewer on ``ws://127.0.0.1:port/``; ``messages`` counts what arrived."""

    def __init__(self, port: int, *, secret: str | None, timeout_s: float = 30.0) -> None:
        import msgspec.msgpack
        import viser
        from websockets.sync.client import connect
        from websockets.typing import Subprotocol

        from app.dashboard.roles import SECRET_HEADER

        deadline = time.monotonic() + timeout_s
        while True:
            try:
                self.ws: Any = connect(
                    f"ws://127.0.0.1:{port}/",
                    subprotocols=[Subprotocol(f"viser-v{viser.__version__}")],
                    additional_headers={SECRET_HEADER: secret} if secret is not None else None,
                    max_size=None,
                )
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)
        self.messages = 0
        self.first_message_s: float | None = None
        self.last_message_s: float | None = None
        self._reader = threading.Thread(target=self._drain, daemon=True, name="viewer")
        self._reader.start()
        self.ws.send(msgspec.msgpack.encode(_CAMERA))

    def _drain(self) -> None:
        try:
            for _ in self.ws:
                now = time.monotonic()
                self.messages += 1
                if self.first_message_s is None:
                    self.first_message_s = now
                self.last_message_s = now
        except Exception:  # closed, reset or dropped: the viewer is gone
            return

    def rate_hz(self) -> float:
        if self.first_message_s is None or self.last_message_s is None or self.last_message_s <= self.first_message_s:
            return 0.0
        return self.messages / (self.last_message_s - self.first_message_s)

    def close(self) -> None:
        """Leave with a websocket close frame."""
        self.ws.close()
        self._reader.join(timeout=5.0)

    def drop(self) -> None:
        """Vanish: reset the TCP connection, no close frame."""
        sock: socket.socket = self.ws.socket
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        sock.close()
        self._reader.join(timeout=5.0)
