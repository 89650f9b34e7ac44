"""Fixtures of the API tests: a real app + store on a temp data dir, a fake bus bridge."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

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


@pytest.fixture(scope="session")
def cross_bmap_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A behavioural map of the bundled cross map: the shipped one if it fits, else built once (~5 s)."""
    from shared.behaviour.classifier import load_model
    from shared.bmap.artefact import BehaviouralMap, BehaviouralMapError, default_bmap_path, model_identity
    from shared.bmap.build import build_behavioural_map
    from shared.maps.loading import load_map

    fmap = load_map("cross")
    model = load_model("default")
    shipped = default_bmap_path("cross")
    if shipped.is_file():
        try:
            BehaviouralMap.load(shipped, fmap=fmap, model_id=model_identity(model))
            return shipped
        except BehaviouralMapError:
            pass
    out = tmp_path_factory.mktemp("bmap") / "cross.npz"
    return build_behavioural_map(fmap, model, seed=0).save(out)


def install_bmap(store, map_id: str, npz: Path, artefact_id: str = "bmap-test") -> str:
    """Register an existing artefact file as the map's active behavioural map (as a build job would)."""
    import shutil

    from services.api.bmap_access import geometry_key, summarise
    from shared.bmap.artefact import BehaviouralMap

    d = store.artefact_dir(artefact_id)
    d.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(npz, d / npz.name)
    bm = BehaviouralMap.load(d / npz.name)
    summary = {**summarise(bm), "geometry_key": geometry_key(store.load_map(map_id))}
    store.add_artefact(map_id, artefact_id, f"bmaps/{artefact_id}/{npz.name}", map_hash=bm.map_hash,
                       model_id=bm.model_id, summary=summary)
    return artefact_id


@pytest.fixture
def planning_client(client: TestClient, cross_bmap_path: Path) -> TestClient:
    """``client`` with an active behavioural map on the cross map."""
    install_bmap(client.app.state.ctx.store, "cross", cross_bmap_path)
    return client


@pytest.fixture(scope="session")
def rooms(tmp_path_factory: pytest.TempPathFactory) -> tuple[Any, Path]:
    """A 12 x 6 m box: a 1 m block at (4, 3), a full-height divider at x 8…8.5 (the right room is
    cut off), and its behavioural map (built once)."""
    from shared import maps as map_io
    from shared.behaviour.classifier import load_model
    from shared.bmap.build import build_behavioural_map

    def poly(x0: float, y0: float, x1: float, y1: float, kind: str) -> dict[str, Any]:
        ring = [[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]]
        return {"type": "Feature", "properties": {"kind": kind}, "geometry": {"type": "Polygon", "coordinates": [ring]}}

    gj = {"type": "FeatureCollection", "name": "rooms", "features": [
        poly(0, 0, 12, 6, "wall"), poly(3.5, 2.5, 4.5, 3.5, "obstacle"), poly(8, 0, 8.5, 6, "obstacle")]}
    fmap = map_io.read_geojson(gj)
    out = tmp_path_factory.mktemp("bmap") / "rooms.npz"
    return fmap, build_behavioural_map(fmap, load_model("default"), seed=0).save(out)
