"""The status body cache (services/api/status_cache.py): rendered once per bus update or store write, the same
JSON as the schema; a destination or a cancel shows in the next status; an unknown robot is still 404."""

from __future__ import annotations

from services.api.schemas import RobotStatus
from services.api.status_cache import StatusCache, render
from shared.bus.messages import Pose
from tests.api.conftest import AUTH


def test_cache_keeps_a_body_for_its_key_only():
    c = StatusCache(ttl_s=3600.0)
    c.put("walker1", (1, 0), 10.0, b"old")
    c.put("walker1", (2, 0), 5.0, b"older render")  # rendered earlier than the kept one: not kept
    assert c._bodies["walker1"][2] == b"old"
    c._bodies["walker1"] = ((1, 0), float("inf"), b"old")  # rendered "in the future": fresh for the whole test
    assert c.get("walker1", (1, 0)) == b"old"
    assert c.get("walker1", (2, 0)) is None and c.get("walker1", (1, 1)) is None and c.get("walker2", (1, 0)) is None
    assert c.hits == 1 and c.misses == 3


def test_cache_expires_after_its_ttl():
    c = StatusCache(ttl_s=0.0)
    c.put("walker1", (1, 0), 0.0, b"x")
    assert c.get("walker1", (1, 0)) is None


def test_rendered_body_is_the_schema_by_alias(client):
    ctx = client.app.state.ctx
    body = client.get("/robots/walker1/status")
    assert body.headers["content-type"] == "application/json"
    st = body.json()
    assert "lambda" in st and "lambda_" not in st
    assert RobotStatus.model_validate(st).robot_id == "walker1"
    assert render(ctx.robot_status("walker1")) == ctx.status_body("walker1")


def test_a_new_sample_changes_the_status(client, bridge):
    ctx = client.app.state.ctx
    ctx.statuses.ttl_s = 3600.0  # only a new key may change the body
    bridge.states.update("walker1", Pose(seq=1, x_m=1.0, y_m=10.0, theta_rad=0.0))
    a = client.get("/robots/walker1/status").json()
    assert client.get("/robots/walker1/status").json() == a  # served from the cache
    assert ctx.statuses.hits >= 1
    bridge.states.update("walker1", Pose(seq=2, x_m=2.5, y_m=10.0, theta_rad=0.0))
    assert client.get("/robots/walker1/status").json()["pose"]["x"] == 2.5


def test_a_destination_and_its_cancel_show_in_the_next_status(planning_client, bridge):
    client = planning_client
    client.app.state.ctx.statuses.ttl_s = 3600.0
    bridge.states.update("walker1", Pose(seq=1, x_m=2.0, y_m=10.0, theta_rad=0.0))
    assert client.get("/robots/walker1/status").json()["mission"] is None
    r = client.post("/robots/walker1/destination", json={"place": "east", "map_id": "cross"}, headers=AUTH)
    assert r.status_code == 201, r.text
    m = client.get("/robots/walker1/status").json()["mission"]  # no new bus sample: the store write is the key
    assert m["mission_id"] == r.json()["mission_id"] and m["place"] == "east" and m["map_id"] == "cross"
    assert client.delete("/robots/walker1/destination", headers=AUTH).status_code == 200
    assert client.get("/robots/walker1/status").json()["mission"] is None


def test_unknown_robot_status_is_still_404(client):
    for _ in range(2):
        r = client.get("/robots/ghost/status")
        assert r.status_code == 404 and r.json()["kind"] == "unknown_robot"
