"""/robots: status from the bus (fake bridge), SSE events, destination validation and errors."""

from __future__ import annotations

import json

from shared.messages import Confidence, ControllerDiagnostics, MotorState, Pose
from tests.api.conftest import AUTH


def feed(bridge, robot="walker1", x=1.0, y=10.0):
    s = bridge.states
    s.update(robot, Pose(robot_id=robot, seq=1, x_m=x, y_m=y, theta_rad=0.5))
    s.update(robot, ControllerDiagnostics(robot_id=robot, seq=1, mode="guiding", cell_ix=1, cell_iy=10,
                                          ref_class="straight", epsilon=0.8, **{"lambda": 0.3}, torque_left_nm=1.5))
    s.update(robot, Confidence(robot_id=robot, seq=1, p_left=0.1, p_right=0.2, p_straight=0.7, latent=[0.0] * 5))
    s.update(robot, MotorState(robot_id=robot, seq=1, state="ok", driver="sim", applied_left_nm=1.4, applied_right_nm=-0.2))
    s.liveliness(robot, "controller", True)


def test_configured_robot_is_known_before_it_is_seen(client):
    robots = client.get("/robots").json()
    assert robots == [{"robot_id": "walker1", "configured": True, "seen": False, "services": []}]
    st = client.get("/robots/walker1/status").json()
    assert st["pose"] is None and st["mode"] is None and st["services"]["controller"] is False
    assert st["map_id"] == "cross"


def test_status_reports_everything_seen_on_the_bus(client, bridge):
    feed(bridge)
    st = client.get("/robots/walker1/status").json()
    assert st["pose"]["x"] == 1.0 and st["pose"]["theta"] == 0.5 and st["pose"]["age_s"] >= 0
    assert st["cell"] == {"ix": 1, "iy": 10} and st["ref_class"] == "straight"
    assert st["confidence"]["straight"] == 0.7 and st["lambda"] == 0.3 and st["epsilon"] == 0.8
    assert st["torques"]["command_left_nm"] == 1.5 and st["torques"]["applied_left_nm"] == 1.4
    assert st["mode"] == "guiding" and st["motor_state"] == "ok"
    assert st["services"]["controller"] is True and st["services"]["localiser"] is False


def test_a_robot_seen_on_the_bus_becomes_known(client, bridge):
    assert client.get("/robots/walker7/status").status_code == 404
    feed(bridge, "walker7")
    assert "walker7" in [r["robot_id"] for r in client.get("/robots").json()]
    assert client.get("/robots/walker7/status").json()["pose"]["x"] == 1.0


def test_unknown_robot_404_with_reason(client):
    for method, path in (("GET", "/robots/ghost/status"), ("GET", "/robots/ghost/events"),
                         ("POST", "/robots/ghost/destination"), ("DELETE", "/robots/ghost/destination")):
        r = client.request(method, path, json={"x": 1, "y": 10} if method == "POST" else None, headers=AUTH)
        assert r.status_code == 404, (method, path, r.text)
        assert "unknown robot 'ghost'" in r.json()["detail"] and r.json()["kind"] == "unknown_robot"


def test_events_stream_status_as_sse(client, bridge):
    feed(bridge)
    with client.stream("GET", "/robots/walker1/events?limit=3") as r:
        assert r.status_code == 200 and r.headers["content-type"].startswith("text/event-stream")
        text = "".join(r.iter_text())
    events = [e for e in text.split("\n\n") if e.strip()]
    assert len(events) == 3
    data = [json.loads(next(ln[6:] for ln in e.splitlines() if ln.startswith("data: "))) for e in events]
    assert all(d["robot_id"] == "walker1" and d["pose"]["x"] == 1.0 for d in data)
    assert all(e.startswith("event: status") for e in events)


def test_destination_without_pose_is_409(client):
    r = client.post("/robots/walker1/destination", json={"x": 1.0, "y": 10.0}, headers=AUTH)
    assert r.status_code == 409 and r.json()["kind"] == "no_pose"
    assert "humanav/walker1/pose" in r.json()["detail"]


def test_destination_input_validation(client, bridge):
    feed(bridge)
    bad = [
        {},
        {"x": 1.0},
        {"x": 1.0, "y": 2.0, "place": "west"},
        {"x": "one", "y": 2.0},
        {"x": 1e300, "y": 2.0},
        {"place": ""},
        {"x": 1.0, "y": 2.0, "colour": "red"},
        {"place": "west", "map_id": "../etc"},
    ]
    for body in bad:
        r = client.post("/robots/walker1/destination", json=body, headers=AUTH)
        assert r.status_code == 422, (body, r.text)
        assert r.json()["message"], body
    r = client.post("/robots/walker1/destination", json={"place": "nowhere"}, headers=AUTH)
    assert r.status_code == 404 and r.json()["kind"] == "unknown_place" and "west" in r.json()["detail"]
    r = client.post("/robots/walker1/destination", json={"place": "west", "map_id": "nomap"}, headers=AUTH)
    assert r.status_code == 404 and "nomap" in r.json()["detail"]


def test_destination_needs_an_active_behavioural_map(client, bridge):
    feed(bridge)
    up = client.post("/maps", files={"file": ("plain.geojson", client.get("/maps/cross/geojson").content,
                                              "application/json")}, data={"map_id": "plain"}, headers=AUTH)
    assert up.status_code == 201
    r = client.post("/robots/walker1/destination", json={"place": "west", "map_id": "plain"}, headers=AUTH)
    assert r.status_code == 409 and r.json()["kind"] == "no_bmap" and "POST /maps/plain/behavioural-maps" in r.json()["detail"]


def test_stale_pose_is_409(client, bridge):
    feed(bridge)
    client.app.state.ctx.settings.api.pose_max_age_s = 1e-6
    r = client.post("/robots/walker1/destination", json={"place": "west"}, headers=AUTH)
    assert r.status_code == 409 and r.json()["kind"] == "stale_pose"


def test_cancel_without_mission_is_409(client):
    r = client.delete("/robots/walker1/destination", headers=AUTH)
    assert r.status_code == 409 and r.json()["kind"] == "no_mission"
    assert client.get("/robots/walker1/destination").status_code == 404
