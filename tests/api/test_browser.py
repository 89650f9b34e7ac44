"""The web page in a real headless Chromium (Debian /usr/bin/chromium, driven by playwright):
it loads, draws the map, shows the live pose, and a click on the map sends a mission that a
bus subscriber receives (real router + api process via the harness)."""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

from services.launcher import free_port
from shared.bus.messages import Mission, Pose

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]
TOKEN = "browser-token"
SHOT = Path(os.environ.get("HUMANAV_SCREENSHOT_DIR", Path(__file__).resolve().parents[2] / "out")) / "api-page.png"

pytestmark = [
    pytest.mark.integration,
    pytest.mark.slow,
    pytest.mark.skipif(not Path(CHROMIUM).exists(),
                       reason=f"Debian chromium not installed at {CHROMIUM} (apt-get install chromium)"),
]


def _to_page(box: dict, bounds: list[float], x: float, y: float) -> tuple[float, float]:
    """World (x, y) → page pixel, with the same fit as app.js (3 % padding, y up)."""
    x0, y0, x1, y1 = bounds
    pad = 0.03 * max(x1 - x0, y1 - y0)
    s = box["width"] / (x1 - x0 + 2 * pad)
    return box["x"] + (x - (x0 - pad)) * s, box["y"] + (y1 + pad - y) * s


@contextmanager
def _page(port: int) -> Iterator[tuple[Any, list[str]]]:
    """Headless Chromium on the API's page at ``port``, loaded and ready: (the page, the errors it raises)."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        try:
            page = browser.new_page(viewport={"width": 1200, "height": 900})
            errors: list[str] = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(f"http://127.0.0.1:{port}/")
            page.wait_for_selector("body[data-ready='1']", timeout=30_000)
            yield page, errors
        finally:
            browser.close()


def test_click_on_the_map_sends_a_mission(harness, tmp_path):
    port = free_port()
    harness.start("api", env={"HUMANAV_API__PORT": str(port), "HUMANAV_API__TOKEN": TOKEN}, timeout=90)
    stop = threading.Event()

    def poses() -> None:  # the localiser's stand-in: the walker stands at the west end of the cross
        seq = 0
        while not stop.is_set():
            harness.publish(harness.keys.pose, Pose(seq=seq, x_m=2.0, y_m=10.0, theta_rad=0.0))
            seq += 1
            stop.wait(0.1)

    pub = threading.Thread(target=poses, daemon=True)
    pub.start()
    missions = harness.collect(harness.keys.mission, Mission)
    try:
        # a usable behavioural map (the shipped one, or one built now if it does not fit the installed model)
        import httpx

        from services.reliability.api_latency import ensure_bmap

        with httpx.Client(base_url=f"http://127.0.0.1:{port}", headers={"Authorization": f"Bearer {TOKEN}"},
                          timeout=60) as c:
            deadline = time.monotonic() + 10
            while c.get("/robots/walker1/status").json()["pose"] is None and time.monotonic() < deadline:
                time.sleep(0.05)
            r = ensure_bmap(c, "walker1", {"place": "centre", "map_id": "cross"})
            assert r.status_code == 201, r.text
            warm_id = r.json()["mission_id"]
            missions.wait_for(lambda m: m.mission_id == warm_id, timeout=30)
            assert c.delete("/robots/walker1/destination").status_code == 200
        with _page(port) as (page, errors):
            page.fill("#token", TOKEN)
            page.dispatch_event("#token", "change")
            page.wait_for_function("document.getElementById('s-pose').textContent.startsWith('x 2.00')", timeout=30_000)
            assert page.locator("#places button").count() >= 4  # cross: centre, west, east, north, south
            box = page.locator("#canvas").bounding_box()
            assert box is not None
            info = page.evaluate("fetch('/maps/cross').then(r => r.json())")
            px, py = _to_page(box, info["bounds"], 18.0, 10.0)  # east arm
            page.mouse.click(px, py)
            m = missions.wait_for(lambda m: m.mission_id != warm_id, timeout=30)
            assert abs(m.goal_x_m - 18.0) < 0.1 and abs(m.goal_y_m - 10.0) < 0.1
            page.wait_for_function("document.getElementById('message').textContent.includes('sent')", timeout=30_000)
            page.wait_for_function(f"document.getElementById('s-mission').textContent.includes('{m.mission_id}')",
                                   timeout=30_000)
            page.wait_for_timeout(300)
            SHOT.parent.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(SHOT), full_page=True)
            # a click inside a wall block gets a clear refusal on the page, and no mission
            n = len([x for x in missions.messages if x.mission_id != warm_id])
            px, py = _to_page(box, info["bounds"], 4.0, 4.0)
            page.mouse.click(px, py)
            page.wait_for_function("document.getElementById('message').className === 'error'", timeout=30_000)
            assert "422" in page.text_content("#message")
            assert len([x for x in missions.messages if x.mission_id != warm_id]) == n
            assert errors == []
    finally:
        stop.set()
        pub.join(1)


def test_set_pose_on_the_page_starts_the_localiser(harness):
    """Start from nothing: the cross map has no markers; 'Set pose', a click and a drag east on the page put
    an InitialPose on the bus, the real localiser takes it and the page shows the walker there."""
    from shared.bus.messages import InitialPose

    port = free_port()
    harness.start("motor-bridge", env={"HUMANAV_MOTOR__DRIVER": "null"})
    harness.start("localiser", "api", env={"HUMANAV_API__PORT": str(port), "HUMANAV_API__TOKEN": TOKEN,
                                           "HUMANAV_API__POSE_CONFIRM_S": "3"}, timeout=90)  # fmt: skip
    initial = harness.collect(harness.keys.initial_pose, InitialPose)
    with _page(port) as (page, errors):
        assert "Set pose" in page.text_content("#s-pose")  # no pose yet: the page says what to do
        page.fill("#token", TOKEN)
        page.dispatch_event("#token", "change")
        page.click("#set-pose")
        box = page.locator("#canvas").bounding_box()
        assert box is not None
        info = page.evaluate("fetch('/maps/cross').then(r => r.json())")
        x0, y0 = _to_page(box, info["bounds"], 2.0, 10.0)
        x1, y1 = _to_page(box, info["bounds"], 3.0, 11.0)  # heading north-east: 45°
        page.mouse.move(x0, y0)
        page.mouse.down()
        page.mouse.move((x0 + x1) / 2, (y0 + y1) / 2)
        page.mouse.move(x1, y1)
        page.mouse.up()
        m = initial.wait_for(timeout=30)
        assert abs(m.x_m - 2.0) < 0.1 and abs(m.y_m - 10.0) < 0.1 and abs(m.theta_rad - 0.785) < 0.05
        assert m.source == "api" and m.map_hash
        page.wait_for_function("document.getElementById('message').textContent.includes('pose set')", timeout=30_000)
        page.wait_for_function("document.getElementById('s-pose').textContent.startsWith('x 2.0')", timeout=30_000)
        assert errors == []
    assert harness.status("localiser", pred=lambda s: s.counters.get("initial_pose.accepted", 0) == 1).info["epoch"] == "1"
