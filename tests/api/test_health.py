"""GET /health (compose healthcheck) and the web page assets (no CDN)."""

from __future__ import annotations

import re


def test_health_ok(client):
    r = client.get("/health")
    assert r.status_code == 200
    body = r.json()
    assert body["status"] == "ok" and body["store"] == "ok" and body["maps"] >= 2
    assert body["bus"] is True and body["jobs_running"] == 0


def test_health_503_when_store_is_broken(client):
    client.app.state.ctx.store.close()
    r = client.get("/health")
    assert r.status_code == 503 and r.json()["status"] == "degraded"


def test_page_and_assets_are_local(client):
    page = client.get("/")
    assert page.status_code == 200 and "text/html" in page.headers["content-type"]
    assert "<canvas" in page.text
    refs = re.findall(r'(?:src|href)="([^"]+)"', page.text)
    assert refs and all(r.startswith("/static/") for r in refs), refs
    for ref in refs:
        asset = client.get(ref)
        assert asset.status_code == 200, ref
        assert not re.search(r"https?://", asset.text), f"{ref} references a remote URL"
