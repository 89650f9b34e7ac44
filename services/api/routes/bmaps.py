"""``/maps/{map_id}/behavioural-maps``: build jobs (start, progress, cancel) and their results
(summary, cells for the web page, PNG); the latest finished build becomes the active one."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Depends
from fastapi.responses import FileResponse

from services.api.context import ApiContext, ApiError
from services.api.deps import get_ctx, require_token
from services.api.schemas import BmapInfo, BmapList, BuildRequest, Ident, JobInfo, Problem
from services.api.store import ArtefactRecord, JobRecord

router = APIRouter(prefix="/maps/{map_id}/behavioural-maps", tags=["behavioural maps"])
ERRORS: dict[int | str, dict[str, Any]] = {401: {"model": Problem}, 404: {"model": Problem}, 409: {"model": Problem}}


def job_out(j: JobRecord) -> dict[str, Any]:
    return {
        "id": j.id, "map_id": j.map_id, "state": j.state, "fraction": round(j.fraction, 4), "stage": j.stage,
        "artefact_id": j.artefact_id, "error": j.error,
        "params": {k: v for k, v in j.params.items() if not k.startswith("_")},
        "created_s": j.created_s, "updated_s": j.updated_s,
    }  # fmt: skip


def bmap_out(ctx: ApiContext, a: ArtefactRecord, active: str | None) -> dict[str, Any]:
    fmap = ctx.store.load_map(a.map_id)
    return {
        "id": a.id, "map_id": a.map_id, "active": a.id == active, "map_hash": a.map_hash,
        "matches_map": ctx.artefact_matches(a, fmap), "model_id": a.model_id,
        "summary": {k: v for k, v in a.summary.items() if k != "geometry_key"}, "job_id": a.job_id,
        "created_s": a.created_s,
    }  # fmt: skip


def _artefact(ctx: ApiContext, map_id: str, bmap_id: str) -> ArtefactRecord:
    if bmap_id == "active":
        rec = ctx.store.get_map(map_id)
        if rec.active_bmap_id is None:
            raise ApiError(404, f"map {map_id!r} has no active behavioural map; build one with "
                                f"POST /maps/{map_id}/behavioural-maps")
        bmap_id = rec.active_bmap_id
    return ctx.store.get_artefact(bmap_id, map_id)


@router.get("", response_model=BmapList, responses=ERRORS)
def list_bmaps(map_id: Ident, ctx: ApiContext = Depends(get_ctx)) -> dict[str, Any]:
    rec = ctx.store.get_map(map_id)
    return {
        "active_bmap_id": rec.active_bmap_id,
        "behavioural_maps": [bmap_out(ctx, a, rec.active_bmap_id) for a in ctx.store.list_artefacts(map_id)],
        "jobs": [job_out(j) for j in ctx.store.list_jobs(map_id)],
    }


@router.post("", status_code=202, response_model=JobInfo, responses=ERRORS, dependencies=[Depends(require_token)])
def start_build(map_id: Ident, body: BuildRequest | None = None, ctx: ApiContext = Depends(get_ctx)) -> dict[str, Any]:
    """Start a build job (a separate process); poll ``jobs/{job_id}`` for progress."""
    ctx.store.get_map(map_id)
    params = (body or BuildRequest()).model_dump(exclude_none=True)
    return job_out(ctx.jobs.start(map_id, params))


@router.get("/jobs/{job_id}", response_model=JobInfo, responses=ERRORS)
def get_job(map_id: Ident, job_id: Ident, ctx: ApiContext = Depends(get_ctx)) -> dict[str, Any]:
    """Progress: ``state``, ``fraction`` (0…1), ``stage``; ``artefact_id`` once done."""
    return job_out(ctx.store.get_job(job_id, map_id))


@router.delete("/jobs/{job_id}", response_model=JobInfo, responses=ERRORS, dependencies=[Depends(require_token)])
def cancel_job(map_id: Ident, job_id: Ident, ctx: ApiContext = Depends(get_ctx)) -> dict[str, Any]:
    """Cancel a queued or running build (its process is terminated)."""
    ctx.store.get_job(job_id, map_id)
    return job_out(ctx.jobs.cancel(job_id))


@router.get("/{bmap_id}", response_model=BmapInfo, responses=ERRORS)
def get_bmap(map_id: Ident, bmap_id: Ident, ctx: ApiContext = Depends(get_ctx)) -> dict[str, Any]:
    """Summary of a behavioural map (``active`` = the map's active one)."""
    a = _artefact(ctx, map_id, bmap_id)
    return bmap_out(ctx, a, ctx.store.get_map(map_id).active_bmap_id)


@router.get("/{bmap_id}/cells", responses=ERRORS)
def get_cells(map_id: Ident, bmap_id: Ident, ctx: ApiContext = Depends(get_ctx)) -> dict[str, Any]:
    """Grid and per-cell dominant class (what the web page colours)."""
    from services.api.bmap_access import cells

    a = _artefact(ctx, map_id, bmap_id)
    return {"id": a.id, **cells(ctx.load_bmap(a))}


@router.get("/{bmap_id}/png", responses={**ERRORS, 200: {"content": {"image/png": {}}}}, response_class=FileResponse)
def get_bmap_png(map_id: Ident, bmap_id: Ident, ctx: ApiContext = Depends(get_ctx)) -> FileResponse:
    return FileResponse(ctx.bmap_png(_artefact(ctx, map_id, bmap_id)), media_type="image/png")


@router.post("/{bmap_id}/activate", response_model=BmapInfo, responses=ERRORS, dependencies=[Depends(require_token)])
def activate(map_id: Ident, bmap_id: Ident, ctx: ApiContext = Depends(get_ctx)) -> dict[str, Any]:
    """Make an earlier behavioural map the active one."""
    a = _artefact(ctx, map_id, bmap_id)
    if not ctx.artefact_matches(a, ctx.store.load_map(map_id)):
        raise ApiError(409, f"behavioural map {a.id} was built for other walls of map {map_id!r}", "stale_bmap")
    ctx.store.set_active(map_id, a.id)
    return bmap_out(ctx, a, a.id)
