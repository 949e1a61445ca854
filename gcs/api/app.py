"""The FastAPI application: routes under ``/api/v1``, ``/health``, ``/metrics``, the dashboard.

:func:`create_app` holds what the whole app shares (the lifespan that opens the store and the
vehicle links, the body cap, the error handlers) and includes one router a resource:

- :mod:`.routes_fields`: fields and obstacles; :mod:`.routes_plans`: plans and exports;
- :mod:`.routes_missions`: missions and their commands, events;
- :mod:`.routes_coverage`: a mission's coverage, images and report;
- :mod:`.routes_vehicles`: vehicles and tank fills; :mod:`.routes_live`: the dashboard's
  config and the telemetry WebSocket;
- :mod:`.routes_system`: ``/health``, ``/metrics`` and the dashboard's files.

They share :mod:`.deps` (the prefix, the state on ``app.state``, records or 404),
:mod:`.views` (records as response models), :mod:`.errors` (``Problem`` bodies, handlers,
the body cap), :mod:`.auth` and :mod:`.schemas`; none of them imports this module.

Handlers that plan or hit the database are plain ``def`` (FastAPI runs them in its thread
pool), so the event loop that streams setpoints is never held by a request; handlers that
command a flying mission are ``async`` (the runtime lives on the loop). Every write that
belongs together is one store transaction: a refused request leaves nothing behind.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi.exceptions import RequestValidationError
from starlette.exceptions import HTTPException as StarletteHTTPException

from gcs.api import (
    routes_coverage,
    routes_fields,
    routes_live,
    routes_missions,
    routes_plans,
    routes_system,
    routes_vehicles,
)
from gcs.api.errors import (
    ERRORS,
    BodyLimit,
    http_error,
    service_error,
    store_error,
    validation_error,
)
from gcs.config import Settings
from gcs.mission.service import MissionService, ServiceError
from gcs.planning.planner import warm_up as warm_up_planner
from gcs.store import Store, StoreError

log = logging.getLogger(__name__)


def create_app(settings: Settings | None = None) -> FastAPI:
    """The service's app; its lifespan opens the store and the vehicle links."""
    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        store = Store(settings.database_url)
        service = MissionService(settings, store)
        app.state.store, app.state.service = store, service
        await service.start()
        # compile the planner's APF step (gcs.planning.apf_jit) off the loop now, so the
        # first plan request does not wait for it
        warm = asyncio.get_running_loop().run_in_executor(None, warm_up_planner)
        if settings.auth_required and not settings.api_keys:
            log.warning("no API keys configured (GCS_API_KEYS): every request will get 401")
        try:
            yield
        finally:
            await service.close()
            store.close()
            with contextlib.suppress(Exception):
                await warm

    app = FastAPI(
        title="agrifleet GCS",
        version="1",
        summary="Mission service for formations of crop-spraying drones",
        lifespan=lifespan,
        responses=ERRORS,
    )
    app.state.settings = settings
    app.add_middleware(BodyLimit, limit=settings.max_body_bytes)
    app.add_exception_handler(StarletteHTTPException, http_error)  # also FastAPI's 400, 405
    app.add_exception_handler(RequestValidationError, validation_error)
    app.add_exception_handler(ServiceError, service_error)
    app.add_exception_handler(StoreError, store_error)

    app.include_router(routes_fields.router)
    app.include_router(routes_plans.router)
    app.include_router(routes_missions.router)
    app.include_router(routes_coverage.router)
    app.include_router(routes_vehicles.router)
    app.include_router(routes_live.router)
    app.include_router(routes_system.router)
    routes_system.mount_dashboard(app)  # last: a mount at / answers what no route took
    return app
