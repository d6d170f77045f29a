"""The gateway app: a short assembly of one router per resource.

``create_app()`` opens its bus session at startup unless a ready :class:`GatewayState` is given
(tests inject one; so can an embedding program).
"""

from __future__ import annotations

from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi.staticfiles import StaticFiles

from services import __version__
from services.common.bus import BusOptions
from services.gateway.guard import Guard, Limits
from services.gateway.routes import config, detections, health, liveview, metrics, status
from services.gateway.routes.liveview import STATIC
from services.gateway.settings import GatewaySettings, get_settings
from services.gateway.state import GatewayState


def create_app(settings: GatewaySettings | None = None, bus: BusOptions | None = None,
               state: GatewayState | None = None) -> FastAPI:
    @asynccontextmanager
    async def lifespan(app: FastAPI):
        if state is not None:
            app.state.gateway = state
            yield
            return
        opened = GatewayState.open(settings or get_settings(), bus or BusOptions())
        app.state.gateway = opened
        try:
            yield
        finally:
            opened.close()

    app = FastAPI(title="lostcargo gateway", version=__version__, lifespan=lifespan,
                  description="Status, configuration and live detections of a lostcargo vehicle.")
    for r in (health.router, status.router, config.router, detections.router, metrics.router, liveview.router):
        app.include_router(r)
    app.mount("/static", StaticFiles(directory=STATIC), name="static")
    app.add_middleware(Guard, limits=_limits)  # outermost of ours: nothing runs before it
    return app


def _limits(scope: dict) -> Limits | None:
    # Starlette puts the app in the scope before its middleware runs; the state comes with the lifespan
    state = getattr(scope["app"].state, "gateway", None)
    return state.limits if state is not None else None
