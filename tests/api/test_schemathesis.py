"""The OpenAPI document says what the API does.

1. ``schemathesis --config-file tests/api/schemathesis.toml run <url>/openapi.json --checks all`` (every
   check, with the token header) against a real HTTP server: no server error, no undocumented status, no
   schema-valid request refused by the validator (tests/api/st_hooks.py), no schema-violating request
   accepted, ``Allow`` headers complete, responses conforming to their schemas.
2. Property-based fuzzing in process (schemathesis' pytest integration): no 5xx.

Bounded (few examples per operation, a fixed seed); the event stream is limited with ``limit``; build
jobs use a quick target that copies the shipped behavioural map, never the real builder.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest
import schemathesis
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, settings

from services.api.app import create_app
from services.launcher import free_port
from shared.bus.messages import Pose, SnapshotReply
from shared.settings import load_settings
from tests.api.conftest import TOKEN
from tests.api.fakes import FakeBridge

pytestmark = pytest.mark.slow

HERE = Path(__file__).resolve().parent
TARGET = "tests.api.fakes:shipped_bmap_target"


def _app(data: Path):
    cfg = load_settings(api={"data_dir": str(data), "token": TOKEN, "max_upload_bytes": 100_000, "pose_max_age_s": 0,
                             "pose_confirm_s": 0.05})  # fmt: skip
    bridge = FakeBridge(localiser=True)  # a published initial pose comes back as the robot's pose
    bridge.snapshot_reply = SnapshotReply(path="/data/recordings/snapshots/x.mcap", messages=3, start_s=1.0, end_s=2.0)
    bridge.states.update("walker1", Pose(seq=1, x_m=1.0, y_m=10.0, theta_rad=0.0))
    return create_app(cfg, bridge, job_target=TARGET)


APP_DIR = Path(tempfile.mkdtemp(prefix="humanav-schemathesis-"))
APP = _app(APP_DIR / "data")
schema = schemathesis.openapi.from_asgi("/openapi.json", APP)


@pytest.fixture(scope="module")
def app():
    yield APP
    APP.state.ctx.close()
    shutil.rmtree(APP_DIR, ignore_errors=True)


@pytest.fixture
def server(tmp_path: Path):
    """The API (fake bus side, real store) served over HTTP by uvicorn on a free loopback port."""
    import uvicorn

    app = _app(tmp_path / "data")
    port = free_port()
    srv = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning", lifespan="on"))
    t = threading.Thread(target=srv.run, daemon=True)
    t.start()
    deadline = time.monotonic() + 30
    while not srv.started:
        assert t.is_alive() and time.monotonic() < deadline, "uvicorn did not start"
        time.sleep(0.02)
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        srv.should_exit = True
        t.join(10)
        app.state.ctx.close()


def test_schemathesis_checks_all_finds_nothing(server, tmp_path):
    cmd = [sys.executable, "-m", "schemathesis.cli", "--config-file", str(HERE / "schemathesis.toml"), "run",
           f"{server}/openapi.json", "--checks", "all", "-H", f"Authorization: Bearer {TOKEN}",
           "--max-examples", "25", "--seed", "1", "--workers", "1", "--no-color"]  # fmt: skip
    env = {**os.environ, "SCHEMATHESIS_HOOKS": str(HERE / "st_hooks.py"), "NO_COLOR": "1"}
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=tmp_path, env=env)
    text = out.stdout + out.stderr
    assert out.returncode == 0, text[-8000:]
    m = re.search(r"(\d+) generated, (\d+) passed", text)
    assert m and m.group(1) == m.group(2) and int(m.group(1)) > 500, text[-3000:]


def test_every_operation_documents_its_errors(app):
    doc = TestClient(app).get("/openapi.json").json()
    for path, item in doc["paths"].items():
        for method, op in item.items():
            codes = set(op["responses"])
            assert "500" in codes, (method, path)
            if "requestBody" in op:
                assert {"400", "413", "422"} <= codes, (method, path, codes)
            if any(s for s in op.get("security", [])):
                assert "401" in codes, (method, path)
    dest = doc["paths"]["/robots/{robot_id}/destination"]["post"]["requestBody"]["content"]["application/json"]["schema"]
    ref = dest["$ref"].rsplit("/", 1)[-1]
    one_of = doc["components"]["schemas"][ref]["oneOf"]
    assert [sorted(b["required"]) for b in one_of] == [["x", "y"], ["place"]]
    assert all(b["additionalProperties"] is False for b in one_of)
    form = doc["paths"]["/maps"]["post"]["requestBody"]["content"]["multipart/form-data"]
    body = doc["components"]["schemas"][form["schema"]["$ref"].rsplit("/", 1)[-1]]
    assert body["properties"]["image"]["format"] == "binary" and "anyOf" not in body["properties"]["image"]
    assert "text/plain" in form["encoding"]["file"]["contentType"]
    build = doc["paths"]["/maps/{map_id}/behavioural-maps"]["post"]["responses"]["202"]["links"]
    assert build["job"]["parameters"] == {"map_id": "$request.path.map_id", "job_id": "$response.body#/id"}
    ops = {op["operationId"] for item in doc["paths"].values() for op in item.values()}
    links = [lk for item in doc["paths"].values() for op in item.values() for r in op["responses"].values()
             for lk in r.get("links", {}).values()]  # fmt: skip
    assert len(links) >= 9 and all(lk["operationId"] in ops for lk in links)


def test_options_and_405_list_every_method_of_the_path(app):
    c = TestClient(app)
    r = c.options("/maps/cross")
    assert r.status_code == 204
    assert set(r.headers["allow"].split(", ")) == {"DELETE", "GET", "HEAD", "OPTIONS", "PATCH", "PUT"}
    r = c.put("/maps")
    assert r.status_code == 405 and set(r.headers["allow"].split(", ")) == {"GET", "HEAD", "OPTIONS", "POST"}
    assert c.options("/no/such/path").status_code == 404


@schema.parametrize()
@settings(max_examples=12, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
def test_no_server_errors(case, app):
    if case.path.endswith("/events"):
        case.query = {**(case.query or {}), "limit": 1}
    headers = {"Authorization": f"Bearer {TOKEN}"}
    response = case.call(headers=headers)
    assert response.status_code < 500, f"{case.method} {case.formatted_path} → {response.status_code}: {response.text[:500]}"
    # stop any build a fuzzed request started, so the next operation is independent
    ctx = app.state.ctx
    for job_id in ctx.jobs.running():
        try:
            ctx.jobs.cancel(job_id)
        except Exception:  # noqa: BLE001 - it may have finished meanwhile
            pass


def test_openapi_lists_the_documented_routes(app):
    paths = set(TestClient(app).get("/openapi.json").json()["paths"])
    for p in ("/maps", "/maps/{map_id}", "/maps/{map_id}/behavioural-maps", "/robots/{robot_id}/destination",
              "/robots/{robot_id}/pose", "/robots/{robot_id}/snapshot", "/robots/{robot_id}/status",
              "/robots/{robot_id}/events", "/health"):
        assert p in paths
