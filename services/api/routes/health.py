"""``GET /health`` (compose healthcheck): 200 when the store answers, 503 otherwise."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Depends
from fastapi.responses import JSONResponse

from services.api.context import ApiContext
from services.api.deps import get_ctx
from services.api.schemas import Health

router = APIRouter(tags=["health"])


@router.get("/health", response_model=Health, responses={503: {"model": Health}})
def health(ctx: ApiContext = Depends(get_ctx)) -> Any:
    from importlib.metadata import PackageNotFoundError, version

    try:
        ver = version("humanav")
    except PackageNotFoundError:
        ver = "dev"
    try:
        n = len(ctx.store.list_maps())
        store = "ok"
    except Exception as exc:  # noqa: BLE001 - reported, not raised
        n, store = 0, f"error: {exc}"
    body = {"status": "ok" if store == "ok" else "degraded", "store": store, "bus": bool(ctx.bridge.connected),
            "maps": n, "jobs_running": len(ctx.jobs.running()), "version": ver}
    return JSONResponse(body, status_code=200 if store == "ok" else 503)
