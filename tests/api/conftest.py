"""Fixtures of the API tests: a real app + store on a temp data dir, a fake bus bridge."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from services.api.app import create_app
from shared.settings import Settings, load_settings
from tests.api.fakes import FakeBridge

TOKEN = "test-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


@pytest.fixture
def api_settings(tmp_path: Path) -> Settings:
    return load_settings(api={"data_dir": str(tmp_path / "data"), "token": TOKEN, "max_upload_bytes": 200_000,
                              "robots": ["walker1"], "pose_max_age_s": 0})


@pytest.fixture
def bridge() -> FakeBridge:
    return FakeBridge()


@pytest.fixture
def client(api_settings: Settings, bridge: FakeBridge) -> Iterator[TestClient]:
    app = create_app(api_settings, bridge, job_target="tests.api.fakes:slow_target")
    try:
        with TestClient(app) as c:
            yield c
    finally:
        app.state.ctx.close()
