"""The FastAPI application: ``create_app(settings, bus_bridge=None)``.

Routers: maps, behavioural maps, robots, health; the web page at ``/`` (static files under
``/static``, no CDN). Errors are JSON ``{"detail": ..., "kind": ...}``; pydantic validation
errors keep FastAPI's 422 format (``detail`` lists location and message of each problem) with
``kind`` ``validation``; a 422 of another kind is a request the schema allows that the map or the
robot's state refuses (a goal in a wall, a map file that does not parse).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse
from fastapi.staticfiles import StaticFiles

from services.api.bus_bridge import Bridge, NullBridge
from services.api.context import ApiContext, ApiError
from services.api.deps import UploadLimit
from services.api.jobs import DEFAULT_TARGET, JobManager
from services.api.openapi import AllowedMethods, install
from services.api.plan_worker import PlanWorker
from services.api.store import Store, StoreError
from shared.maps.model import MapError
from shared.settings import Settings, get_settings

log = logging.getLogger("humanav.api")
STATIC = Path(__file__).resolve().parent / "static"


def create_app(
    settings: Settings | None = None,
    bus_bridge: Bridge | None = None,
    *,
    store: Store | None = None,
    job_target: str = DEFAULT_TARGET,
) -> FastAPI:
    """Build the app (the caller closes it: ``app.state.ctx.close()``). ``bus_bridge`` None = no bus
    (:class:`NullBridge`); ``store`` None = open
    ``settings.api.data_dir``. Bundled maps are registered at first start (``api.register_bundled``)."""
    settings = settings or get_settings()
    owns: list[Any] = []
    if store is None:
        store = Store(settings.api.data_dir)
        owns.append(store)
    bridge = bus_bridge if bus_bridge is not None else NullBridge(tuple(settings.api.robots))
    jobs = JobManager(store, max_jobs=settings.api.max_jobs, target=job_target)
    ctx = ApiContext(settings=settings, store=store, bridge=bridge, jobs=jobs, owns=owns,
                     plan_worker=PlanWorker() if settings.api.plan_process else None)  # fmt: skip
    if settings.api.register_bundled:
        from services.api.bmap_access import register_bundled

        try:
            done = register_bundled(store, log=log)
            if done:
                log.info("registered bundled: %s", ", ".join(done))
        except Exception as exc:  # noqa: BLE001 - the API still starts; the reason is logged
            log.error("cannot register the bundled maps: %s", exc)

    app = FastAPI(
        title="humanav API",
        version="1",
        description="Destinations, maps, behavioural maps and live status of humanav walkers. "
        "Mutating endpoints need `Authorization: Bearer <settings.api.token>`.",
    )
    app.state.ctx = ctx
    app.add_middleware(UploadLimit, limit=settings.api.max_upload_bytes)
    app.add_middleware(AllowedMethods, router_app=app)  # OPTIONS and 405: the path's every method in Allow
    install(app)  # the OpenAPI document completed: 400 / 413 / 500, multipart fields (services/api/openapi.py)

    @app.exception_handler(ApiError)
    async def _api_error(_: Request, exc: ApiError) -> JSONResponse:
        return JSONResponse({"detail": exc.reason, "kind": exc.kind}, status_code=exc.status)

    @app.exception_handler(StoreError)
    async def _store_error(_: Request, exc: StoreError) -> JSONResponse:
        return JSONResponse({"detail": exc.reason, "kind": None}, status_code=exc.status)

    @app.exception_handler(MapError)
    async def _map_error(_: Request, exc: MapError) -> JSONResponse:
        return JSONResponse({"detail": f"invalid map: {exc}", "kind": "bad_map"}, status_code=422)

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, exc: Exception) -> JSONResponse:
        log.exception("%s %s failed", request.method, request.url.path)
        return JSONResponse({"detail": f"internal error: {type(exc).__name__}: {exc}"[:500], "kind": "internal"},
                            status_code=500)

    @app.exception_handler(RequestValidationError)
    async def _validation(_: Request, exc: RequestValidationError) -> JSONResponse:
        errs = []
        for e in exc.errors():
            loc = ".".join(str(p) for p in e.get("loc", ()))
            errs.append({"loc": list(e.get("loc", ())), "msg": e.get("msg", ""), "type": e.get("type", ""),
                         "where": loc})
        text = "; ".join(f"{e['where']}: {e['msg']}" for e in errs[:5])
        return JSONResponse({"detail": errs, "kind": "validation", "message": text}, status_code=422)

    from services.api.routes import bmaps, health, maps, robots

    app.include_router(health.router)
    app.include_router(maps.router)
    app.include_router(bmaps.router)
    app.include_router(robots.router)
    app.mount("/static", StaticFiles(directory=str(STATIC)), name="static")

    @app.get("/", include_in_schema=False)
    def index() -> FileResponse:
        return FileResponse(STATIC / "index.html", media_type="text/html")

    return app
