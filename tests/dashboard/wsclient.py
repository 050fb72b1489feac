"""A raw viser websocket client for tests: sends GUI updates as any browser could, ignoring the page."""

from __future__ import annotations

import threading
from types import TracebackType
from typing import Any

import msgspec.msgpack
import viser
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect


class RawClient:
    """Connects like the viser page (its subprotocol), drains what the server sends, sends what we say.

    ``path`` and ``origin`` let it connect as a browser does through the front door (``/view``, its Origin).
    """

    def __init__(
        self,
        port: int,
        *,
        headers: dict[str, str] | None = None,
        query: str = "",
        path: str = "/",
        origin: str | None = None,
    ) -> None:
        self.ws: ClientConnection = connect(
            f"ws://127.0.0.1:{port}{path}{query}",
            subprotocols=[f"viser-v{viser.__version__}"],  # type: ignore[list-item]
            additional_headers=headers or {},
            origin=origin,  # type: ignore[arg-type]
            max_size=None,
        )
        self.received = 0
        self._reader = threading.Thread(target=self._drain, daemon=True)
        self._reader.start()
        # viser counts a client as connected (and runs on_client_connect) at its first camera message.
        self._send(
            {
                "type": "ViewerCameraMessage",
                "wxyz": (1.0, 0.0, 0.0, 0.0),
                "position": (0.0, -0.3, 0.3),
                "fov": 1.0,
                "near": 0.01,
                "far": 10.0,
                "image_height": 480,
                "image_width": 640,
                "look_at": (0.0, 0.0, 0.0),
                "up_direction": (0.0, 0.0, 1.0),
            }
        )

    def _drain(self) -> None:
        try:
            for _ in self.ws:
                self.received += 1
        except ConnectionClosed:
            pass

    def _send(self, message: dict[str, Any]) -> None:
        self.ws.send(msgspec.msgpack.encode(message))

    def gui_update(self, uuid: str, **updates: Any) -> None:
        self._send({"type": "GuiUpdateMessage", "uuid": uuid, "updates": updates})

    def close(self) -> None:
        self.ws.close()
        self._reader.join(timeout=2.0)

    def __enter__(self) -> RawClient:
        return self

    def __exit__(self, *_: type[BaseException] | BaseException | TracebackType | None) -> None:
        self.close()
