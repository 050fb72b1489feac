"""``create_app(settings)``: the FastAPI front door; the Zenoh session, the records and the proxy to the 3D
dashboard (:mod:`app.api.proxy`, on ``settings.dashboard_port``) open in its lifespan."""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator, Callable
from contextlib import AbstractAsyncContextManager, asynccontextmanager

from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware
from fastapi.staticfiles import StaticFiles

from app.api.attempts import AttemptTracker
from app.api.auth import CommandRateLimiter, TokenTable
from app.api.busview import BusView
from app.api.context import ApiContext
from app.api.costmaps import CostmapCache
from app.api.handlers import install_handlers
from app.api.middleware import BodySizeLimit, SecurityHeaders
from app.api.proxy import ViewProxy
from app.api.records import RecordsDB
from app.api.routers import costmap, gains, grasp, health, pages, recordings, scenarios, sessions, state, stitch, view
from app.api.settings import ApiSettings
from app.bus.schemas import Optimum
from app.services.settings import Settings

__all__ = ["API_PREFIX", "create_app"]

API_PREFIX = "/api/v1"
_log = logging.getLogger("app.api")


def _lifespan(settings: Settings, api: ApiSettings) -> Callable[[FastAPI], AbstractAsyncContextManager[None]]:
    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        from app.bus.session import open_session

        db = RecordsDB(api.database_path)
        interrupted = db.mark_interrupted()
        if interrupted:
            _log.warning("%d unfinished attempt(s) from before a restart marked interrupted", interrupted)
        session = open_session(connect=settings.connect, config_file=settings.zenoh_config)
        bus = BusView(session, settings.bus_keys())

        def newest_optimum() -> Optimum | None:
            latest = bus.latest(bus.optimum)
            return None if latest is None else latest.message

        attempts = AttemptTracker(db, scenario=lambda: ctx.scenario, optimum=newest_optimum)
        ctx = ApiContext(
            settings=settings,
            api=api,
            tokens=TokenTable(api.tokens),
            limiter=CommandRateLimiter(api.command_rate_per_s, api.command_burst),
            bus=bus,
            db=db,
            attempts=attempts,
            costmaps=CostmapCache(api.costmap_cache_size),
            scenario=settings.scenario,
            interrupted_at_start=interrupted,
        )

        bus.on_taken.append(ctx.attempts.on_taken)
        bus.on_outcome.append(ctx.attempts.on_outcome)
        app.state.ctx = ctx
        secret = settings.dashboard_secret.get_secret_value() if settings.dashboard_secret is not None else None
        app.state.view_proxy = view_proxy = ViewProxy(
            port=settings.dashboard_port, timeout_s=api.dashboard_timeout_s, secret=secret
        )
        try:
            yield
        finally:
            await view_proxy.aclose()
            bus.close()
            session.close()
            db.close()

    return lifespan


def create_app(settings: Settings, api: ApiSettings | None = None) -> FastAPI:
    """The front door for the system of ``settings`` (bus endpoint, scenario), with ``api`` (default: environment)."""
    api = api if api is not None else ApiSettings()
    app = FastAPI(
        title="NeedleGuide",
        version="1",
        description="REST front door of NeedleGuide: guidance state, gains, grasps, training records.",
        lifespan=_lifespan(settings, api),
        docs_url=None,  # /docs and /openapi.json are served behind a token (routers.pages)
        redoc_url=None,
        openapi_url=None,
    )
    install_handlers(app)
    for module in (health, state, scenarios, gains, grasp, stitch, sessions, costmap, recordings):
        app.include_router(module.router, prefix=API_PREFIX)
    app.include_router(pages.router)
    app.include_router(view.router)
    static = api.web_dir / "static"
    if static.is_dir():
        app.mount("/static", StaticFiles(directory=static), name="static")
    if api.cors_origins:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=api.cors_origins,
            allow_methods=["GET", "PUT", "POST"],
            allow_headers=["Authorization", "Content-Type"],
        )
    app.add_middleware(BodySizeLimit, max_bytes=api.max_body_bytes)
    app.add_middleware(SecurityHeaders)
    return app
