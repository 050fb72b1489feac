"""``needleguide service api``: the front door under uvicorn on 127.0.0.1 (port from ``NEEDLEGUIDE_API_PORT``).

With no tokens configured, fresh ones are generated and one sign-in link per role is printed on stderr. The
front door also proxies the 3D dashboard (``/view/``, :mod:`app.api.proxy`) on ``NEEDLEGUIDE_DASHBOARD_PORT``.
"""

from __future__ import annotations

import sys

from app.api.settings import ApiSettings, sign_in_links
from app.services.settings import Settings

__all__ = ["main"]


def main(settings: Settings, api: ApiSettings | None = None) -> int:
    import uvicorn

    from app.api.app import create_app

    configured = api if api is not None else ApiSettings()
    api_settings = configured.with_generated_tokens()
    print(f"[needleguide] front door: http://{api_settings.host}:{api_settings.port}/", file=sys.stderr, flush=True)
    if not configured.tokens:
        for role, link in sign_in_links(api_settings).items():
            print(f"[needleguide]   {role:<10} {link}", file=sys.stderr, flush=True)
    uvicorn.run(
        create_app(settings, api_settings),
        host=api_settings.host,
        port=api_settings.port,
        log_level="warning",
        ws_per_message_deflate=False,  # the proxied scene stream: deflate costs CPU for little (viser turns it off too)
    )
    return 0
