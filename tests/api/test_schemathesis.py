"""Property-based fuzzing of every operation in the OpenAPI schema (schemathesis v4): no 5xx.

Bounded (few examples per operation); the event stream is limited with ``limit``; build jobs
use the quick test target, never the real builder.
"""

from __future__ import annotations

import pytest
import schemathesis
import shutil
import tempfile
from pathlib import Path

from fastapi.testclient import TestClient
from hypothesis import HealthCheck, settings

from services.api.app import create_app
from shared.settings import load_settings
from tests.api.conftest import TOKEN
from shared.bus.messages import Pose
from tests.api.fakes import FakeBridge

pytestmark = pytest.mark.slow


def _app():
    data = Path(tempfile.mkdtemp(prefix="humanav-schemathesis-")) / "data"
    cfg = load_settings(api={"data_dir": str(data), "token": TOKEN, "max_upload_bytes": 100_000, "pose_max_age_s": 0})
    bridge = FakeBridge()
    bridge.states.update("walker1", Pose(seq=1, x_m=1.0, y_m=10.0, theta_rad=0.0))
    return create_app(cfg, bridge, job_target="tests.api.fakes:slow_target"), data.parent


APP, DATA = _app()
schema = schemathesis.openapi.from_asgi("/openapi.json", APP)


@pytest.fixture(scope="module")
def app():
    yield APP
    APP.state.ctx.close()
    shutil.rmtree(DATA, ignore_errors=True)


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
              "/robots/{robot_id}/status", "/robots/{robot_id}/events", "/health"):
        assert p in paths
