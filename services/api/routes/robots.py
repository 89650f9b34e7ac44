"""``/robots``: destinations (plan from the live pose → Mission on the bus), cancel, the initial pose
(→ InitialPose on the bus), incident snapshots (→ the recorder), status, live event stream (SSE)."""

from __future__ import annotations

import asyncio
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Query, Request, Response
from fastapi.responses import StreamingResponse
from starlette.concurrency import run_in_threadpool

from services.api.context import ApiContext, ApiError
from services.api.deps import get_ctx, get_ctx_async, require_token
from services.api.schemas import (
    CancelOut,
    DestinationIn,
    Ident,
    MissionOut,
    PoseIn,
    PoseOut,
    Problem,
    RobotInfo,
    RobotStatus,
    SnapshotIn,
    SnapshotOut,
)

router = APIRouter(prefix="/robots", tags=["robots"])
ERRORS: dict[int | str, dict[str, Any]] = {
    401: {"model": Problem}, 404: {"model": Problem}, 409: {"model": Problem}, 422: {"model": Problem},
}  # fmt: skip


@router.get("", response_model=list[RobotInfo])
def list_robots(ctx: ApiContext = Depends(get_ctx)) -> list[dict[str, Any]]:
    out = []
    for r in ctx.bridge.states.robots():
        st = ctx.bridge.states.get(r)
        assert st is not None
        out.append({"robot_id": r, "configured": st.configured, "seen": st.seen, "services": sorted(st.services)})
    return out


@router.post("/{robot_id}/destination", status_code=201, response_model=MissionOut, responses=ERRORS,
             dependencies=[Depends(require_token)])  # fmt: skip
def set_destination(robot_id: Ident, body: DestinationIn, ctx: ApiContext = Depends(get_ctx)) -> dict[str, Any]:
    """Plan from the robot's current pose to ``{x, y}`` or ``{place}`` and publish the mission.

    409 when no pose is known (or it is stale) or the map has no behavioural map; 422 when the
    goal is in a wall, outside the map or unreachable; 404 for an unknown robot, map or place.
    """
    return ctx.set_destination(robot_id, body)


@router.get("/{robot_id}/destination", response_model=MissionOut, responses=ERRORS)
def get_destination(robot_id: Ident, ctx: ApiContext = Depends(get_ctx)) -> dict[str, Any]:
    """The robot's current mission with its route (GeoJSON)."""
    ctx.robot_or_404(robot_id)
    cur = ctx.store.current_mission(robot_id)
    if cur is None:
        raise ApiError(404, f"robot {robot_id!r} has no active mission", "no_mission")
    return ctx.mission_out(cur)


@router.delete("/{robot_id}/destination", response_model=CancelOut, responses=ERRORS,
               dependencies=[Depends(require_token)])  # fmt: skip
def cancel_destination(robot_id: Ident, ctx: ApiContext = Depends(get_ctx)) -> dict[str, Any]:
    """Cancel the current mission (MissionCancel on the bus; the controller goes idle)."""
    return ctx.cancel_destination(robot_id)


@router.post("/{robot_id}/pose", status_code=200, response_model=PoseOut,
             responses={**ERRORS, 202: {"model": PoseOut, "description": "published; the localiser has not (yet) "
                                        "published a pose from it (settings.api.pose_confirm_s)"}},
             dependencies=[Depends(require_token)])  # fmt: skip
def set_pose(robot_id: Ident, body: PoseIn, response: Response, ctx: ApiContext = Depends(get_ctx)) -> dict[str, Any]:
    """Tell the localiser where the walker is (start from nothing: a map without floor markers).

    Validated against the robot's map (422: in a wall or outside it), then published as an
    ``InitialPose`` on ``humanav/<robot>/pose/initial``: the localiser resets its filter, the live path
    restarts. 200 once the localiser has published a pose from it (``taken``), 202 when it has not
    within ``settings.api.pose_confirm_s``; 409 while a mission is active (cancel it first).
    """
    taken, out = ctx.set_pose(robot_id, body)
    if not taken:
        response.status_code = 202
    return out


@router.post("/{robot_id}/snapshot", status_code=201, response_model=SnapshotOut,
             responses={**ERRORS, 503: {"model": Problem, "description": "no recorder answered"}},
             dependencies=[Depends(require_token)])  # fmt: skip
def snapshot(robot_id: Ident, body: SnapshotIn | None = None, ctx: ApiContext = Depends(get_ctx)) -> dict[str, Any]:
    """Incident snapshot: the recorder writes the last ``record.snapshot_s`` seconds of the bus to an MCAP
    file under ``<record.dir>/snapshots/``. 503 when no recorder runs, 409 when it has snapshots off."""
    return ctx.snapshot(robot_id, body or SnapshotIn())


async def _status_body(ctx: ApiContext, robot_id: str) -> bytes:
    """The cached body on the event loop; a new one rendered in the thread pool (it may read the store), once:
    the requests arriving meanwhile wait for that render (a new pose would otherwise start one per client)."""
    body = ctx.cached_status(robot_id)
    if body is not None:
        return body
    pending = ctx.status_renders
    fut = pending.get(robot_id)
    if fut is None or fut.get_loop() is not asyncio.get_running_loop():
        fut = pending[robot_id] = asyncio.ensure_future(run_in_threadpool(ctx.status_body, robot_id))
        fut.add_done_callback(lambda f: pending.pop(robot_id, None) if pending.get(robot_id) is f else None)
    return await asyncio.shield(fut)


@router.get("/{robot_id}/status", response_model=RobotStatus, response_model_by_alias=True, responses=ERRORS)
async def status(robot_id: Ident, ctx: ApiContext = Depends(get_ctx_async)) -> Any:
    """Pose, cell, reference class, confidence, λ, torques, guidance mode, service liveliness."""
    # the body is validated against RobotStatus when rendered (services/api/status_cache.py), then reused
    return Response(await _status_body(ctx, robot_id), media_type="application/json")


@router.get("/{robot_id}/events", responses={**ERRORS, 200: {"content": {"text/event-stream": {}}}},
            response_class=StreamingResponse)  # fmt: skip
async def events(
    robot_id: Ident,
    request: Request,
    limit: Annotated[int | None, Query(ge=1, le=1_000_000, description="stop after this many events")] = None,
    ctx: ApiContext = Depends(get_ctx_async),
) -> StreamingResponse:
    """Server-sent events: the status (as ``GET …/status``) at ``settings.api.events_hz`` (≥ 10 Hz)."""
    await run_in_threadpool(ctx.robot_or_404, robot_id)
    period = 1.0 / ctx.settings.api.events_hz

    async def gen() -> Any:
        n = 0
        loop = asyncio.get_running_loop()
        next_t = loop.time()
        while limit is None or n < limit:
            if await request.is_disconnected():
                return
            body = (await _status_body(ctx, robot_id)).decode()
            yield f"event: status\nid: {n}\ndata: {body}\n\n"
            n += 1
            next_t += period
            await asyncio.sleep(max(0.0, next_t - loop.time()))

    return StreamingResponse(gen(), media_type="text/event-stream",
                             headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})
