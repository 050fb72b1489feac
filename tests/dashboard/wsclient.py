"""A raw viser websocket client for tests: sends GUI updates as any browser could, ignoring the page."""

from __future__ import annotations

import threading
from collections.abc import Sequence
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

    def gizmo(
        self,
        name: str,
        owner: int | str,
        *,
        phase: str = "update",
        position: Sequence[float] = (0.0, 0.0, 0.0),
        wxyz: Sequence[float] = (1.0, 0.0, 0.0, 0.0),
    ) -> None:
        """What the page sends while a transform gizmo is dragged: start, updates with the pose, end.
        ``owner`` is the scope the page echoes: the client id of a client-scoped gizmo, "" for a shared one."""
        message: dict[str, Any] = {"name": name, "owner": str(owner)}
        if phase == "start":
            self._send({"type": "TransformControlsDragStartMessage", **message})
        elif phase == "end":
            self._send({"type": "TransformControlsDragEndMessage", **message})
        else:
            pose = {"position": tuple(float(v) for v in position), "wxyz": tuple(float(v) for v in wxyz)}
            self._send({"type": "TransformControlsUpdateMessage", **message, **pose})

    def trigger(self, uuid: str) -> None:
        """A command-palette command or its hotkey."""
        self._send({"type": "CommandTriggerMessage", "uuid": uuid})

    def close(self) -> None:
        self.ws.close()
        self._reader.join(timeout=2.0)

    def __enter__(self) -> RawClient:
        return self

    def __exit__(self, *_: type[BaseException] | BaseException | TracebackType | None) -> None:
        self.close()
