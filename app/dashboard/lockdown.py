"""What a browser may not make the viser server do, whatever its role: no public share links.

viser's client has a share button; a click sends ``ShareUrlRequest`` and the server opens a tunnel to a
public relay, which would put the 3D view (and every control behind it) on the internet without the
front door's token and Origin checks. :func:`refuse_share_links` hides the button and replaces the
server's handlers of the share messages with one that refuses, counts (as a rejected message on
:data:`SHARE_KEY`) and logs.
"""

from __future__ import annotations

import logging
from typing import Any

from viser import _messages

from app.bus.counters import MessageCounters

__all__ = ["SHARE_KEY", "refuse_share_links"]

SHARE_KEY = "viser/share_url"  # the counters' name for refused share requests
_SHARE_MESSAGES = (_messages.ShareUrlRequest, _messages.ShareUrlDisconnect)


def refuse_share_links(server: Any, counters: MessageCounters, log: logging.Logger) -> None:
    """Hide viser's share button and refuse every share request from any client of ``server``."""
    server.gui.configure_theme(show_share_button=False)
    websocket_server = server._websock_server

    def refuse(client_id: int, message: Any) -> None:
        reason = f"client {client_id} asked for a public share link ({type(message).__name__}); refused"
        counters.reject(SHARE_KEY, reason)
        log.warning("%s", reason)

    for message_cls in _SHARE_MESSAGES:
        if message_cls in websocket_server._incoming_handlers:
            websocket_server.unregister_handler(message_cls)
        websocket_server.register_handler(message_cls, refuse)
