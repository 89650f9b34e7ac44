"""kill -9 of the real api process (``humanav run api`` via the harness) during uploads leaves
the store consistent: every registered map is complete; after a restart everything works."""

from __future__ import annotations

import json
import signal
import threading
import time

import httpx
import pytest

from services.api.store import Store
from services.launcher import free_port
from shared import maps as map_io
from shared.maps.loading import load_map

pytestmark = [pytest.mark.integration, pytest.mark.slow]
TOKEN = "kill9-token"


def _env(tmp_path, port):
    return {"HUMANAV_API__PORT": str(port), "HUMANAV_API__TOKEN": TOKEN, "HUMANAV_API__DATA_DIR": str(tmp_path / "data"),
            "HUMANAV_API__MAX_UPLOAD_BYTES": str(50_000_000)}


def _big_geojson() -> bytes:
    """A valid ~1 MB GeoJSON map (the cross map with a finely subdivided boundary: 20k vertices,
    a few seconds of validation in the API, so kills land before, during and after it)."""
    fmap = load_map("cross")
    gj = map_io.to_geojson(fmap)
    wall = next(f for f in gj["features"] if f["properties"]["kind"] == "wall")
    ring = wall["geometry"]["coordinates"][0]
    fine = []
    for (x0, y0), (x1, y1) in zip(ring, ring[1:], strict=False):
        for i in range(5_000):
            t = i / 5_000
            fine.append([x0 + t * (x1 - x0), y0 + t * (y1 - y0)])
    fine.append(ring[0])
    wall["geometry"]["coordinates"][0] = fine
    gj["name"] = "big"
    return json.dumps(gj).encode()


def _slow_multipart(data: bytes, started: threading.Event, chunk: int = 16384, pause: float = 0.02):
    head = b'--B\r\nContent-Disposition: form-data; name="file"; filename="big.geojson"\r\n\r\n'
    yield head
    for i in range(0, len(data), chunk):
        started.set()
        yield data[i : i + chunk]
        time.sleep(pause)
    yield b"\r\n--B--\r\n"


def _upload(base: str, body, map_id: str | None = None) -> int | str:
    try:
        r = httpx.post(f"{base}/maps", content=body, timeout=60,
                       headers={"Authorization": f"Bearer {TOKEN}", "Content-Type": "multipart/form-data; boundary=B"})
        return r.status_code
    except httpx.HTTPError as exc:
        return type(exc).__name__


def test_kill9_mid_upload_leaves_old_or_new_state(harness, tmp_path):
    port = free_port()
    base = f"http://127.0.0.1:{port}"
    env = _env(tmp_path, port)
    harness.start("api", env=env, timeout=90)
    assert httpx.get(f"{base}/health").json()["status"] == "ok"
    before = {m["id"]: m["content_hash"] for m in httpx.get(f"{base}/maps").json()}
    data = _big_geojson()
    # 1. kill while the body is streaming
    started = threading.Event()
    result: list[int | str] = []
    t = threading.Thread(target=lambda: result.append(_upload(base, _slow_multipart(data, started))))
    t.start()
    assert started.wait(10)
    time.sleep(0.3)
    harness.stack.signal("api", signal.SIGKILL)
    t.join(30)
    assert result and result[0] != 201, f"upload finished before the kill: {result}"
    harness.stack.stop("api")
    store = Store(tmp_path / "data")  # opens like the API would, including recovery
    try:
        assert store.check() == []
        assert {m.id: m.content_hash for m in store.list_maps()} == before
    finally:
        store.close()
    # 2. kill at several moments after the body is complete (during parsing / validation / the write)
    for delay in (0.3, 2.5):
        harness.start("api", env=env, timeout=90)
        t = threading.Thread(target=lambda: result.append(_upload(base, iter([_multipart(data)]))))
        t.start()
        time.sleep(delay)
        harness.stack.signal("api", signal.SIGKILL)
        t.join(30)
        harness.stack.stop("api")
        store = Store(tmp_path / "data")
        try:
            assert store.check() == [], f"inconsistent after kill at {delay} s"
            maps = {m.id: m for m in store.list_maps()}
            assert set(maps) - set(before) <= {"big"}
            if "big" in maps:  # the new state: complete and identical to what was sent
                assert store.load_map("big").content_hash() == map_io.read_geojson(data).content_hash()
        finally:
            store.close()
    # 3. restart: the API works on the recovered store
    harness.start("api", env=env, timeout=90)
    assert httpx.get(f"{base}/health").json()["status"] == "ok"
    ids = {m["id"] for m in httpx.get(f"{base}/maps").json()}
    assert set(before) <= ids
    if "big" not in ids:
        assert _upload(base, iter([_multipart(data)])) == 201
    assert httpx.get(f"{base}/maps/big").json()["id"] == "big"


def _multipart(data: bytes) -> bytes:
    return (b'--B\r\nContent-Disposition: form-data; name="file"; filename="big.geojson"\r\n\r\n' + data
            + b"\r\n--B--\r\n")
