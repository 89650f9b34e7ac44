"""/robots: status from the bus (fake bridge), SSE events, destination validation and errors."""

from __future__ import annotations

import json
import time

import pytest

from shared import maps as map_io
from shared.bus.keys import Keys
from shared.bus.messages import Confidence, ControllerDiagnostics, Mission, MissionCancel, MotorState, Pose
from tests.api.conftest import AUTH, install_bmap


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


# ---------------------------------------------------------------------- through real processes
@pytest.mark.integration
@pytest.mark.slow
def test_real_bus_bridge_status_and_rejects_foreign_robot_ids(harness, tmp_path):
    """The api process sees pose/diag on the bus; a sample whose robot_id differs from its key is dropped."""
    import httpx

    from services.launcher import free_port

    port = free_port()
    harness.start("api", env={"HUMANAV_API__PORT": str(port), "HUMANAV_API__TOKEN": "t"}, timeout=90)
    base = f"http://127.0.0.1:{port}"
    k2 = Keys("walker2")
    deadline = time.monotonic() + 10
    while True:  # periodic topics: publish until seen (the first samples may precede route propagation)
        harness.publish(harness.keys.pose, Pose(seq=1, x_m=3.0, y_m=10.0, theta_rad=0.0))
        harness.publish(k2.pose, Pose(robot_id="walker1", seq=1, x_m=99.0, y_m=99.0, theta_rad=0.0))  # key: walker2
        harness.publish(harness.keys.controller_diag, ControllerDiagnostics(seq=1, mode="idle"))
        st = httpx.get(f"{base}/robots/walker1/status").json()
        if st["pose"] and st["mode"]:
            break
        assert time.monotonic() < deadline, st
        time.sleep(0.05)
    assert st["pose"]["x"] == 3.0 and st["mode"] == "idle" and st["services"]["api"] is True
    w2 = httpx.get(f"{base}/robots/walker2/status")
    assert w2.status_code == 404, "a pose whose robot_id contradicts its key must not make walker2 known"
    # an open event stream does not hold up a clean stop (SIGTERM → exit code 0)
    with httpx.stream("GET", f"{base}/robots/walker1/events", timeout=10) as r:
        assert r.status_code == 200
        next(r.iter_lines())
        assert harness.stack.stop("api") == 0


# ---------------------------------------------------------------------- planning (real route reference)
def test_destination_plans_publishes_and_cancels(planning_client, bridge):
    client = planning_client
    feed(bridge, x=2.0, y=10.0)
    r = client.post("/robots/walker1/destination", json={"x": 18.0, "y": 10.0}, headers=AUTH)
    assert r.status_code == 201, r.text
    out = r.json()
    assert out["map_id"] == "cross" and out["goal"] == {"x": 18.0, "y": 10.0} and out["start"] == {"x": 2.0, "y": 10.0}
    line = out["route"]["geometry"]
    assert line["type"] == "LineString" and len(line["coordinates"]) >= 10
    assert abs(line["coordinates"][0][0] - 2.0) < 0.2 and abs(line["coordinates"][-1][0] - 18.0) < 0.2
    missions = [m for m in bridge.published if isinstance(m, Mission)]
    assert len(missions) == 1
    m = missions[0]
    assert m.mission_id == out["mission_id"] and m.robot_id == "walker1" and m.cells
    assert m.map_hash == client.get("/maps/cross").json()["content_hash"]
    assert client.get("/robots/walker1/destination").json()["mission_id"] == m.mission_id
    st = client.get("/robots/walker1/status").json()
    assert st["mission"]["mission_id"] == m.mission_id
    # the map is in use: delete refused with the reason
    r = client.delete("/maps/cross", headers=AUTH)
    assert r.status_code == 409 and "walker1" in r.json()["detail"]
    # by place name; the new mission supersedes the old one
    r = client.post("/robots/walker1/destination", json={"place": "north"}, headers=AUTH)
    assert r.status_code == 201 and r.json()["place"] == "north"
    second = r.json()["mission_id"]
    r = client.delete("/robots/walker1/destination", headers=AUTH)
    assert r.status_code == 200 and r.json() == {"mission_id": second, "robot_id": "walker1", "state": "cancelled"}
    cancels = [m for m in bridge.published if isinstance(m, MissionCancel)]
    assert [c.mission_id for c in cancels] == [second]
    assert client.get("/robots/walker1/status").json()["mission"] is None


def test_destination_publishes_exactly_the_route_mission(planning_client, bridge, cross_bmap_path):
    """The API's Mission is shared.guidance.missions.route_mission for the same start and goal (the cross
    map and its behavioural map: the shipped models/bmaps/cross.npz when it fits the installed model)."""
    from shared.bmap.artefact import BehaviouralMap
    from shared.guidance.missions import route_mission
    from shared.maps.loading import load_map

    feed(bridge, x=4.0, y=10.0)
    for goal, body in (((10.0, 16.0), {"x": 10.0, "y": 16.0}), ("north", {"place": "north"})):
        r = planning_client.post("/robots/walker1/destination", json={**body, "map_id": "cross"}, headers=AUTH)
        assert r.status_code == 201, r.text
        sent = [m for m in bridge.published if isinstance(m, Mission)][-1]
        fmap = load_map("cross")
        expected = route_mission(fmap, BehaviouralMap.load(cross_bmap_path, fmap=fmap), (4.0, 10.0), goal,
                                 mission_id=r.json()["mission_id"], robot_id="walker1")  # fmt: skip
        assert sent.model_dump(exclude={"stamp_s"}) == expected.model_dump(exclude={"stamp_s"})
        assert r.json()["goal"] == {"x": expected.goal_x_m, "y": expected.goal_y_m}


def test_destination_route_errors_are_4xx_with_reason(planning_client, bridge, rooms):
    """Rooms map: a 1 m block (in_wall), a full-height divider (the right room is unreachable)."""
    client = planning_client
    fmap, npz = rooms
    r = client.post("/maps", files={"file": ("rooms.geojson", json.dumps(map_io.to_geojson(fmap)).encode(),
                                             "application/json")}, headers=AUTH)
    assert r.status_code == 201, r.text
    install_bmap(client.app.state.ctx.store, "rooms", npz, "bmap-rooms")
    feed(bridge, x=1.5, y=3.0)
    cases = [({"x": 4.0, "y": 3.0}, 422, "in_wall"), ({"x": 50.0, "y": 3.0}, 422, "outside"),
             ({"x": 10.5, "y": 3.0}, 422, "unreachable"), ({"place": "attic"}, 404, "unknown_place")]
    for body, status, kind in cases:
        r = client.post("/robots/walker1/destination", json={**body, "map_id": "rooms"}, headers=AUTH)
        assert r.status_code == status, (body, r.text)
        assert r.json()["kind"] == kind and r.json()["detail"], r.json()
    assert not [m for m in bridge.published if isinstance(m, Mission)]
    r = client.post("/robots/walker1/destination", json={"x": 6.5, "y": 4.5, "map_id": "rooms"}, headers=AUTH)
    assert r.status_code == 201, r.text
    # the robot stands in a wall (localisation error): the reason names the start
    feed(bridge, x=4.0, y=3.0)
    r = client.post("/robots/walker1/destination", json={"x": 6.5, "y": 4.5, "map_id": "rooms"}, headers=AUTH)
    assert r.status_code == 422 and "start" in r.json()["detail"]


def test_patch_places_keeps_the_behavioural_map_usable(planning_client, bridge):
    client = planning_client
    feed(bridge, x=2.0, y=10.0)
    r = client.patch("/maps/cross", json={"places": [{"name": "door", "x": 18.0, "y": 10.0}]}, headers=AUTH)
    assert r.status_code == 200
    info = client.get("/maps/cross/behavioural-maps/active").json()
    assert info["matches_map"] is True
    r = client.post("/robots/walker1/destination", json={"place": "door"}, headers=AUTH)
    assert r.status_code == 201, r.text


# ---------------------------------------------------------------------- initial pose and snapshots
def test_set_pose_validates_publishes_and_waits_for_the_localiser(client, bridge):
    from shared.bus.messages import InitialPose
    from shared.maps.loading import load_map

    bridge.localiser = True  # the fake localiser answers with a pose of a new epoch
    r = client.post("/robots/walker1/pose", json={"x": 2.0, "y": 10.0, "theta": 7.0}, headers=AUTH)
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["taken"] is True and body["map_id"] == "cross" and abs(body["theta"] - (7.0 - 2 * 3.141592653589793)) < 1e-9
    assert body["pose"]["x"] == 2.0 and "epoch 1" in body["detail"]
    sent = [m for m in bridge.published if isinstance(m, InitialPose)]
    assert len(sent) == 1 and sent[0].source == "api" and sent[0].map_hash == load_map("cross").content_hash()
    # not confirmed in time (no localiser): 202, with what to check
    bridge.localiser = False
    client.app.state.ctx.settings.api.pose_confirm_s = 0.05
    r = client.post("/robots/walker1/pose", json={"x": 3.0, "y": 10.0, "theta": 0.0}, headers=AUTH)
    assert r.status_code == 202 and r.json()["taken"] is False and "localiser" in r.json()["detail"]
    assert len([m for m in bridge.published if isinstance(m, InitialPose)]) == 2


@pytest.mark.parametrize("body, status, kind", [
    ({"x": 4.0, "y": 4.0, "theta": 0.0}, 422, "bad_pose"),  # inside a block of the cross
    ({"x": -5.0, "y": 10.0, "theta": 0.0}, 422, "bad_pose"),  # outside the map
    ({"x": 2.0, "y": 10.0}, 422, "validation"),
    ({"x": "2", "y": 10.0, "theta": 0.0}, 422, "validation"),
    ({"x": True, "y": 10.0, "theta": 0.0}, 422, "validation"),
    ({"x": 2.0, "y": 10.0, "theta": 0.0, "map_id": "nomap"}, 404, None),
])  # fmt: skip
def test_set_pose_refuses_what_the_map_or_schema_refuses(client, bridge, body, status, kind):
    r = client.post("/robots/walker1/pose", json=body, headers=AUTH)
    assert r.status_code == status, r.text
    if kind:
        assert r.json()["kind"] == kind
    assert bridge.published == []


def test_set_pose_needs_the_token_and_a_known_robot(client, bridge):
    assert client.post("/robots/walker1/pose", json={"x": 2.0, "y": 10.0, "theta": 0.0}).status_code == 401
    r = client.post("/robots/nobody/pose", json={"x": 2.0, "y": 10.0, "theta": 0.0}, headers=AUTH)
    assert r.status_code == 404 and r.json()["kind"] == "unknown_robot"
    assert bridge.published == []


def test_set_pose_during_a_mission_is_409(planning_client, bridge):
    feed(bridge, x=2.0, y=10.0)
    assert planning_client.post("/robots/walker1/destination", json={"x": 18.0, "y": 10.0}, headers=AUTH).status_code == 201
    r = planning_client.post("/robots/walker1/pose", json={"x": 2.0, "y": 10.0, "theta": 0.0}, headers=AUTH)
    assert r.status_code == 409 and r.json()["kind"] == "mission_active" and "DELETE" in r.json()["detail"]
    assert planning_client.delete("/robots/walker1/destination", headers=AUTH).status_code == 200
    client = planning_client
    client.app.state.ctx.settings.api.pose_confirm_s = 0.0
    assert client.post("/robots/walker1/pose", json={"x": 2.0, "y": 10.0, "theta": 0.0}, headers=AUTH).status_code == 202


def test_snapshot_asks_the_recorder(client, bridge):
    from shared.bus.messages import SnapshotReply

    r = client.post("/robots/walker1/snapshot", headers=AUTH)
    assert r.status_code == 503 and r.json()["kind"] == "no_recorder" and "--record" in r.json()["detail"]
    bridge.snapshot_reply = SnapshotReply(path="/d/snapshots/a.mcap", messages=12, start_s=1.0, end_s=31.0)
    r = client.post("/robots/walker1/snapshot", json={"reason": "fall", "note": "she stopped"}, headers=AUTH)
    assert r.status_code == 201 and r.json() == {"robot_id": "walker1", "path": "/d/snapshots/a.mcap", "messages": 12,
                                                 "start_s": 1.0, "end_s": 31.0}  # fmt: skip
    assert bridge.snapshot_requests[-1].reason == "fall" and bridge.snapshot_requests[-1].note == "she stopped"
    bridge.snapshot_reply = SnapshotReply(error="snapshots are off (record.snapshot_s = 0)")
    r = client.post("/robots/walker1/snapshot", headers=AUTH)
    assert r.status_code == 409 and "snapshot_s" in r.json()["detail"]
    assert client.post("/robots/walker1/snapshot").status_code == 401
    assert client.post("/robots/walker1/snapshot", json={"reason": "a/b"}, headers=AUTH).status_code == 422
