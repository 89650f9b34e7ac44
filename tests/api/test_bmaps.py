"""/maps/{id}/behavioural-maps: build jobs in separate processes (progress, cancel, failure),
registration of the result as the active behavioural map."""

from __future__ import annotations

import time

import psutil
import pytest

from tests.api.conftest import AUTH


def wait_job(client, map_id, job_id, pred, timeout=30.0):
    deadline = time.monotonic() + timeout
    seen = []
    while True:
        j = client.get(f"/maps/{map_id}/behavioural-maps/jobs/{job_id}").json()
        seen.append(j)
        if pred(j):
            return j, seen
        assert time.monotonic() < deadline, f"job never matched; last {j}"
        time.sleep(0.05)


@pytest.mark.slow  # a build job process
def test_build_job_runs_in_a_process_reports_progress_and_activates(client):
    r = client.post("/maps/cross/behavioural-maps", json={"seed": 15}, headers=AUTH)  # ~1.5 s build
    assert r.status_code == 202, r.text
    job = r.json()
    assert job["state"] in ("queued", "running") and job["map_id"] == "cross"
    # the API answers while the job runs
    running, _ = wait_job(client, "cross", job["id"], lambda j: j["state"] == "running" and j["fraction"] > 0)
    assert client.get("/health").status_code == 200
    assert "step" in running["stage"]
    assert client.post("/maps/cross/behavioural-maps", json={}, headers=AUTH).status_code == 409  # one at a time
    done, seen = wait_job(client, "cross", job["id"], lambda j: j["state"] in ("done", "failed", "cancelled"))
    assert done["state"] == "done", done
    fractions = [j["fraction"] for j in seen if j["state"] == "running"]
    assert fractions == sorted(fractions) and len(set(fractions)) >= 2
    listing = client.get("/maps/cross/behavioural-maps").json()
    assert listing["active_bmap_id"] == done["artefact_id"]
    assert [b["id"] for b in listing["behavioural_maps"]][-1] == done["artefact_id"]
    info = client.get(f"/maps/cross/behavioural-maps/{done['artefact_id']}").json()
    assert info["active"] and info["matches_map"] and info["summary"] == {"steps": 10}
    assert client.get("/maps/cross").json()["active_bmap_id"] == done["artefact_id"]
    assert client.app.state.ctx.store.check() == []


@pytest.mark.slow  # a build job process
def test_cancel_terminates_the_build_process(client):
    active_before = client.get("/maps/cross").json()["active_bmap_id"]
    job = client.post("/maps/cross/behavioural-maps", json={"seed": 600}, headers=AUTH).json()  # 60 s
    running, _ = wait_job(client, "cross", job["id"], lambda j: j["state"] == "running" and j["fraction"] > 0)
    pid = client.app.state.ctx.store.get_job(job["id"]).pid
    assert pid and psutil.pid_exists(pid)
    r = client.delete(f"/maps/cross/behavioural-maps/jobs/{job['id']}", headers=AUTH)
    assert r.status_code == 200 and r.json()["state"] == "cancelled"
    deadline = time.monotonic() + 5
    while psutil.pid_exists(pid) and psutil.Process(pid).status() != psutil.STATUS_ZOMBIE:
        assert time.monotonic() < deadline, "build process still running after cancel"
        time.sleep(0.05)
    r = client.delete(f"/maps/cross/behavioural-maps/jobs/{job['id']}", headers=AUTH)
    assert r.status_code == 409 and "already finished" in r.json()["detail"]
    assert client.get("/maps/cross").json()["active_bmap_id"] == active_before
    assert [b["job_id"] for b in client.get("/maps/cross/behavioural-maps").json()["behavioural_maps"]] == (
        [None] if active_before else [])
    assert not (client.app.state.ctx.store.root / "bmaps" / job["id"]).exists(), "partial files are removed"


@pytest.mark.slow  # a build job process
def test_failed_build_reports_the_error(client):
    ctx = client.app.state.ctx
    job = ctx.jobs.start("povo2Atrium", {}, target="tests.api.fakes:failing_target")
    done, _ = wait_job(client, "povo2Atrium", job.id, lambda j: j["state"] in ("done", "failed", "cancelled"))
    assert done["state"] == "failed"
    assert "could not cover the map" in done["error"]


def test_bad_build_requests(client):
    assert client.post("/maps/nope/behavioural-maps", json={}, headers=AUTH).status_code == 404
    r = client.post("/maps/cross/behavioural-maps", json={"seed": -1}, headers=AUTH)
    assert r.status_code == 422 and "seed" in r.text
    r = client.post("/maps/cross/behavioural-maps", json={"model": "../../etc"}, headers=AUTH)
    assert r.status_code == 422
    assert client.get("/maps/cross/behavioural-maps/jobs/job-none").status_code == 404
    assert client.get("/maps/cross/behavioural-maps/bmap-none").status_code == 404


@pytest.mark.slow  # a build job process
def test_real_build_registers_an_active_bmap_with_cells_and_png(api_settings, bridge):
    """The default target: shared.bmap.build.build_behavioural_map in a worker process (~10 s)."""
    from fastapi.testclient import TestClient

    from services.api.app import create_app

    app = create_app(api_settings, bridge)
    try:
        with TestClient(app) as client:
            job = client.post("/maps/cross/behavioural-maps", json={"seed": 1, "workers": 1}, headers=AUTH).json()
            done, seen = wait_job(client, "cross", job["id"], lambda j: j["state"] in ("done", "failed", "cancelled"),
                                  timeout=120)
            assert done["state"] == "done", done
            assert any(0 < j["fraction"] < 1 and j["stage"] not in ("", "queued") for j in seen)
            info = client.get("/maps/cross/behavioural-maps/active").json()
            assert info["id"] == done["artefact_id"] and info["matches_map"]
            assert info["summary"]["modes"] > 0 and info["summary"]["coverage"]["covered_fraction"] > 0.5
            cells = client.get("/maps/cross/behavioural-maps/active/cells").json()
            assert len(cells["dominant"]) == cells["nx"] * cells["ny"] and max(cells["dominant"]) >= 0
            png = client.get(f"/maps/cross/behavioural-maps/{done['artefact_id']}/png")
            assert png.status_code == 200 and png.content[:4] == b"\x89PNG"
            assert client.app.state.ctx.store.check() == []
    finally:
        app.state.ctx.close()


def test_bundled_maps_come_with_their_shipped_bmaps_active(client):
    from shared.bmap.artefact import default_bmap_path

    for name in ("cross", "povo2Atrium"):
        assert default_bmap_path(name).is_file(), f"models/bmaps/{name}.npz is not shipped"
        info = client.get(f"/maps/{name}/behavioural-maps/active").json()
        assert info["id"] == f"bmap-{name}-shipped" and info["active"] and info["matches_map"]
        assert info["summary"]["shipped"] is True
    # registration happens once: a restart on the same data dir does not duplicate it
    from services.api.bmap_access import register_bundled

    assert register_bundled(client.app.state.ctx.store) == []


def test_new_walls_make_the_bmap_stale(client):
    """PUT with other walls: the old behavioural map no longer matches and planning says so (409)."""
    import json

    from shared import maps as map_io
    from shared.bus.messages import Pose
    from shared.maps.loading import load_map

    gj = map_io.to_geojson(load_map("cross"))
    wall = next(f for f in gj["features"] if f["properties"]["kind"] == "obstacle")
    ring = wall["geometry"]["coordinates"][0]
    wall["geometry"]["coordinates"][0] = [[x * 0.9 if x < 10 else x, y] for x, y in ring]  # shrink one block
    r = client.put("/maps/cross", files={"file": ("cross.geojson", json.dumps(gj).encode(), "application/json")},
                   headers=AUTH)
    assert r.status_code == 200, r.text
    rec = client.app.state.ctx.store.get_map("cross")
    assert rec.active_bmap_id is not None, "the shipped behavioural map of cross is active"
    assert client.get("/maps/cross/behavioural-maps/active").json()["matches_map"] is False
    client.app.state.ctx.bridge.states.update("walker1", Pose(seq=1, x_m=2.0, y_m=10.0, theta_rad=0.0))
    r = client.post("/robots/walker1/destination", json={"place": "east"}, headers=AUTH)
    assert r.status_code == 409 and r.json()["kind"] == "stale_bmap" and "build a new one" in r.json()["detail"]
