"""Route plans in the worker process (services/api/plan_worker.py): the same plan as in the API process, errors as
in process, a lost worker replaced with the plan made here meanwhile, and the process gone when the API closes."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from services.api.app import create_app
from services.api.plan_worker import PlanFailed
from shared.bus.messages import Pose
from shared.guidance.missions import route_plan
from tests.api.conftest import AUTH, install_bmap
from tests.factories import wait_until


def _running(pid: int) -> bool:
    """The process exists and is not a zombie."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state not in ("Z", "X")


def _cross(ctx):
    fmap = ctx.map_or_404("cross")
    art, bmap = ctx.active_bmap("cross", fmap)
    return fmap, art, bmap


def test_the_worker_plans_exactly_what_the_api_process_would(planning_client) -> None:
    ctx = planning_client.app.state.ctx
    assert ctx.plan_worker is not None  # api.plan_process is on by default
    fmap, art, bmap = _cross(ctx)
    got = ctx.plan_route("cross", fmap, art, bmap, (2.0, 10.0), "east", mission_id="m-1", robot_id="walker1")
    assert ctx.plan_worker.pid is not None and ctx.plan_worker.pid != os.getpid() and ctx.plan_worker.plans == 1
    here = route_plan(fmap, bmap, (2.0, 10.0), "east", mission_id="m-1", robot_id="walker1",
                      goal_tolerance_m=ctx.settings.controller.goal_tolerance_m)  # fmt: skip
    assert got.mission.model_dump(exclude={"stamp_s"}) == here.mission.model_dump(exclude={"stamp_s"})
    assert got.route == here.reference.to_geojson()
    assert ctx.plan_worker.fallbacks == 0


def test_a_route_error_in_the_worker_is_the_same_error_and_the_same_http_answer(planning_client) -> None:
    ctx = planning_client.app.state.ctx
    fmap, art, bmap = _cross(ctx)
    with pytest.raises(PlanFailed) as err:
        ctx.plan_route("cross", fmap, art, bmap, (2.0, 10.0), (0.5, 0.5), mission_id="m-2", robot_id="walker1")
    assert err.value.kind == "route" and err.value.route_kind in ("in_wall", "outside", "unreachable")
    planning_client.app.state.ctx.bridge.states.update("walker1", Pose(seq=1, x_m=2.0, y_m=10.0, theta_rad=0.0))
    r = planning_client.post("/robots/walker1/destination", json={"x": 0.5, "y": 0.5, "map_id": "cross"}, headers=AUTH)
    assert r.status_code == 422 and r.json()["kind"] == err.value.route_kind, r.text
    assert ctx.plan_worker.plans == 2 and ctx.plan_worker.fallbacks == 0


def test_a_killed_worker_is_replaced_and_meanwhile_the_plan_is_made_here(planning_client) -> None:
    ctx = planning_client.app.state.ctx
    fmap, art, bmap = _cross(ctx)
    ctx.plan_route("cross", fmap, art, bmap, (2.0, 10.0), "east", mission_id="m-3", robot_id="walker1")
    first = ctx.plan_worker.pid
    os.kill(first, signal.SIGKILL)
    assert wait_until(lambda: not _running(first), timeout=10.0)  # the killed worker gone
    got = ctx.plan_route("cross", fmap, art, bmap, (2.0, 10.0), "east", mission_id="m-4", robot_id="walker1")
    assert got.mission.mission_id == "m-4" and len(got.mission.cells) > 0
    assert ctx.plan_worker.fallbacks == 1 and ctx.plan_worker.restarts == 1
    ctx.plan_route("cross", fmap, art, bmap, (2.0, 10.0), "east", mission_id="m-5", robot_id="walker1")
    assert ctx.plan_worker.pid not in (None, first) and ctx.plan_worker.fallbacks == 1


def test_closing_the_api_stops_the_worker(planning_client) -> None:
    ctx = planning_client.app.state.ctx
    fmap, art, bmap = _cross(ctx)
    ctx.plan_route("cross", fmap, art, bmap, (2.0, 10.0), "east", mission_id="m-6", robot_id="walker1")
    pid = ctx.plan_worker.pid
    assert _running(pid)
    ctx.plan_worker.close()
    assert wait_until(lambda: not _running(pid), timeout=10.0)  # the worker gone after close


def test_with_plan_process_off_destinations_are_planned_in_the_api_process(api_settings, bridge,
                                                                            cross_bmap_path) -> None:  # fmt: skip
    settings = api_settings.model_copy(update={"api": api_settings.api.model_copy(update={"plan_process": False})})
    app = create_app(settings, bridge)
    try:
        install_bmap(app.state.ctx.store, "cross", cross_bmap_path)
        assert app.state.ctx.plan_worker is None
        with TestClient(app) as c:
            bridge.states.update("walker1", Pose(seq=1, x_m=2.0, y_m=10.0, theta_rad=0.0))
            r = c.post("/robots/walker1/destination", json={"place": "east", "map_id": "cross"}, headers=AUTH)
            assert r.status_code == 201 and r.json()["route"]["properties"]["cells"], r.text
    finally:
        app.state.ctx.close()
