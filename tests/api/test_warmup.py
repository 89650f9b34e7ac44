"""The route planner warm-up (services/api/warmup.py): the first plan on a key runs once, a destination
arriving meanwhile waits for it; the api context warms the configured robots' map in the background."""

from __future__ import annotations

import threading

from services.api.warmup import PlannerWarmup
from shared.bus.messages import Pose
from tests.api.conftest import AUTH


def test_first_use_serialises_the_first_plan_and_then_takes_no_lock():
    w = PlannerWarmup()
    inside, release, order = threading.Event(), threading.Event(), []

    def first() -> None:
        with w.first_use("k") as ready:
            order.append(("first", ready))
            inside.set()
            release.wait(10)

    t1 = threading.Thread(target=first)
    t1.start()
    assert inside.wait(10)
    second_done = threading.Event()

    def second() -> None:
        with w.first_use("k") as ready:
            order.append(("second", ready))
        second_done.set()

    t2 = threading.Thread(target=second)
    t2.start()
    assert not second_done.wait(0.2)  # it waits for the first one (a negative check: no timing asserted)
    release.set()
    t1.join(10)
    t2.join(10)
    assert order == [("first", False), ("second", True)]
    assert w._locks["k"].acquire(blocking=False)  # nobody holds it …
    w._locks["k"].release()
    with w.first_use("k") as ready:  # … and once ready, first_use does not even take it
        assert ready and not w._locks["k"].locked()


def test_warmup_plans_each_target_once_and_reports(tmp_path):
    from shared.maps.loading import load_map

    fmap = load_map("cross")
    w = PlannerWarmup()
    calls = []
    w.start(lambda: [("k1", fmap, "bmap", "cross")], lambda f, b, start, goal: calls.append((start, goal)))
    assert w.done.wait(30)
    assert len(calls) == 1 and calls[0][1] == fmap.places[1].name
    assert "cross" in w.report and "total_ms" in w.report and "error" not in w.report
    with w.first_use("k1") as ready:
        assert ready


def test_a_failed_warmup_is_reported_not_raised():
    w = PlannerWarmup()

    def targets():
        raise RuntimeError("no store")

    w.start(targets, lambda *a: None)
    assert w.done.wait(30)
    assert "no store" in w.report["error"]


def test_api_context_warms_the_default_map_then_plans_without_waiting(planning_client, bridge):
    ctx = planning_client.app.state.ctx
    ctx.start_warmup()
    assert ctx.planner.done.wait(120)
    assert "cross" in ctx.planner.report and "error" not in ctx.planner.report, ctx.planner.report
    bridge.states.update("walker1", Pose(seq=1, x_m=2.0, y_m=10.0, theta_rad=0.0))
    r = planning_client.post("/robots/walker1/destination", json={"place": "east", "map_id": "cross"}, headers=AUTH)
    assert r.status_code == 201, r.text
    assert len(ctx.planner._ready) == 1  # the destination planned on the warmed key
