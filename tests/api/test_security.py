"""Security: bearer token on every mutating endpoint, upload size limit (413), loopback default."""

from __future__ import annotations

import pytest

from shared.settings import load_settings
from tests.api.conftest import AUTH

MUTATING = [
    ("post", "/maps"),
    ("put", "/maps/cross"),
    ("patch", "/maps/cross"),
    ("delete", "/maps/cross"),
    ("post", "/maps/cross/behavioural-maps"),
    ("delete", "/maps/cross/behavioural-maps/jobs/job-x"),
    ("post", "/maps/cross/behavioural-maps/active/activate"),
    ("post", "/robots/walker1/destination"),
    ("delete", "/robots/walker1/destination"),
    ("post", "/robots/walker1/pose"),
    ("post", "/robots/walker1/snapshot"),
]
BODIES = {"destination": {"x": 1, "y": 1}, "pose": {"x": 2.0, "y": 10.0, "theta": 0.0}}


@pytest.mark.parametrize(("method", "path"), MUTATING)
def test_mutating_endpoints_need_the_token(client, method, path):
    r = client.request(method.upper(), path, json=BODIES.get(path.rsplit("/", 1)[-1]))
    assert r.status_code == 401, (method, path, r.text)
    assert "bearer token" in r.json()["detail"] and r.headers["www-authenticate"] == "Bearer"
    r = client.request(method.upper(), path, headers={"Authorization": "Bearer wrong"})
    assert r.status_code == 401 and r.json()["detail"] == "wrong bearer token"


def test_every_mutating_route_is_listed_here(client):
    """A new mutating route must be added to MUTATING (and so be checked for auth)."""
    schema = client.get("/openapi.json").json()
    found = {(m, p) for p, ops in schema["paths"].items() for m in ops if m in ("post", "put", "patch", "delete")}
    listed = {(m, p.replace("/cross", "/{map_id}").replace("/walker1", "/{robot_id}")
                 .replace("/job-x", "/{job_id}").replace("/active/", "/{bmap_id}/")) for m, p in MUTATING}
    assert found == listed
    for p, ops in schema["paths"].items():
        for m, op in ops.items():
            if m in ("post", "put", "patch", "delete"):
                assert op.get("security"), f"{m} {p} has no security requirement in the schema"


def test_reads_are_open(client):
    for path in ("/health", "/maps", "/maps/cross", "/robots", "/robots/walker1/status", "/"):
        assert client.get(path).status_code == 200, path


def test_oversized_upload_is_413_and_not_stored(client):
    big = b"# padding\n" * 30_000  # 300 kB > the 200 kB test limit
    r = client.post("/maps", files={"file": ("big.txt", big, "text/plain")}, headers=AUTH)
    assert r.status_code == 413
    assert "max_upload_bytes" in r.json()["detail"]
    assert all(m["id"] != "big" for m in client.get("/maps").json())


def test_oversized_chunked_upload_is_413(client):
    """No Content-Length (chunked): the body is counted while it streams."""
    head = b'--BOUNDARY\r\nContent-Disposition: form-data; name="file"; filename="big.txt"\r\n\r\n'

    def body():
        yield head
        for _ in range(40):
            yield b"# padding line\n" * 700

    r = client.post("/maps", content=body(), headers={**AUTH, "Content-Type": "multipart/form-data; boundary=BOUNDARY"})
    assert r.status_code == 413, r.text
    assert "max_upload_bytes" in r.json()["detail"]


def test_defaults_bind_loopback():
    s = load_settings()
    assert s.api.host == "127.0.0.1"
    assert s.api.max_upload_bytes > 0
