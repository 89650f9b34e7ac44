"""``/robots``: destinations (plan from the live pose → Mission on the bus), cancel, status,
live event stream (SSE)."""

from __future__ import annotations

import asyncio
import json
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Query, Request
from fastapi.responses import StreamingResponse

from services.api.context import ApiContext, ApiError
from services.api.deps import get_ctx, require_token
from services.api.schemas import CancelOut, DestinationIn, Ident, MissionOut, Problem, RobotInfo, RobotStatus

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


@router.get("/{robot_id}/status", response_model=RobotStatus, response_model_by_alias=True, responses=ERRORS)
def status(robot_id: Ident, ctx: ApiContext = Depends(get_ctx)) -> dict[str, Any]:
    """Pose, cell, reference class, confidence, λ, torques, guidance mode, service liveliness."""
    return ctx.robot_status(robot_id)


@router.get("/{robot_id}/events", responses={**ERRORS, 200: {"content": {"text/event-stream": {}}}},
            response_class=StreamingResponse)  # fmt: skip
async def events(
    robot_id: Ident,
    request: Request,
    limit: Annotated[int | None, Query(ge=1, le=1_000_000, description="stop after this many events")] = None,
    ctx: ApiContext = Depends(get_ctx),
) -> StreamingResponse:
    """Server-sent events: the status (as ``GET …/status``) at ``settings.api.events_hz`` (≥ 10 Hz)."""
    ctx.robot_or_404(robot_id)
    period = 1.0 / ctx.settings.api.events_hz

    async def gen() -> Any:
        n = 0
        loop = asyncio.get_running_loop()
        next_t = loop.time()
        while limit is None or n < limit:
            if await request.is_disconnected():
                return
            body = json.dumps(ctx.robot_status(robot_id), separators=(",", ":"))
            yield f"event: status\nid: {n}\ndata: {body}\n\n"
            n += 1
            next_t += period
            await asyncio.sleep(max(0.0, next_t - loop.time()))

    return StreamingResponse(gen(), media_type="text/event-stream",
                             headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})
