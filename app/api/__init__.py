"""The REST front door: FastAPI app, routers under ``/api/v1``, bearer-token roles, training records.

Owns: HTTP (authentication, roles, origin check, size and rate limits, validation of every value a
browser sends), the training-records database (SQLite by default), the pages of ``web/`` and the proxy to
the 3D dashboard (:mod:`app.api.proxy`, the only way a browser reaches viser). It sits on
the bus like any other client: it reads the optimiser, guidance and grasp services' messages, sends the
documented commands, and computes nothing of its own beyond formatting (the cost map comes from
:mod:`app.optimiser`, gain checks from :mod:`app.control`). Must not import viser or the services'
internals; the Zenoh session is opened in the app's lifespan, never at import.
"""

from app.api.app import create_app
from app.api.settings import ApiSettings, TokenGrant, generate_tokens, sign_in_links

__all__ = ["ApiSettings", "TokenGrant", "create_app", "generate_tokens", "sign_in_links"]
