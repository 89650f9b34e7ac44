"""Destination → Mission latency through the real api process (``humanav bench api``).

Starts a router and the api service (:class:`services.harness.Harness`), publishes a Pose for the robot
(10 Hz), then times ``POST /robots/<id>/destination`` until a bus subscriber receives the Mission,
``requests`` times (goals alternate between the map's places)."""

from __future__ import annotations

import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from services.api.client import build_behavioural_map
from services.reliability.common import ReliabilityError
from services.reliability.load import wait_planner


def ensure_bmap(client: Any, robot_id: str, body: dict[str, Any], timeout: float = 300.0,
                say: Callable[[str], None] | None = None) -> Any:  # fmt: skip
    """POST a destination; when the map has no usable behavioural map (409 no_bmap / stale_bmap, e.g. the
    shipped one was built with another classifier) build one through the API and retry (said on stderr)."""
    say = say or (lambda m: print(m, file=sys.stderr))
    r = client.post(f"/robots/{robot_id}/destination", json=body)
    if r.status_code != 409 or r.json().get("kind") not in ("no_bmap", "stale_bmap"):
        return r
    map_id = body.get("map_id") or client.get(f"/robots/{robot_id}/status").json()["map_id"]
    say(f"{r.json()['detail']}\nbuilding a behavioural map of {map_id} first")
    j = build_behavioural_map(client, map_id, timeout_s=timeout)
    if j["state"] != "done":
        say(f"the behavioural-map build of {map_id} ended {j['state']}: {str(j.get('error') or j.get('detail'))[:200]}")
    return client.post(f"/robots/{robot_id}/destination", json=body)


def _percentile(values: list[float], q: float) -> float:
    import numpy as np

    return float(np.percentile(np.asarray(values), q)) if values else float("nan")


def destination_latency(*, requests: int = 100, map_name: str = "cross",
                        say: Callable[[str], None] | None = None) -> dict[str, Any]:  # fmt: skip
    """p50 / p99 / max ms from POST destination to the Mission on the bus, over ``requests`` destinations.

    Raises ReliabilityError (a map without two places, a failed warm-up) and LaunchError (no API process)."""
    import httpx

    from services.harness import Harness
    from services.launcher import free_port
    from shared.bus.messages import Mission, Pose
    from shared.maps.loading import load_map

    if requests < 1:
        raise ReliabilityError("requests must be at least 1")
    fmap = load_map(map_name)
    places = [p for p in fmap.places]
    if len(places) < 2:
        raise ReliabilityError(f"map {map_name!r} needs two named places for the bench")
    start = places[0]
    port = free_port()
    token = "bench-token"
    with tempfile.TemporaryDirectory(prefix="humanav-bench-api-") as tmp:
        env = {"HUMANAV_API__PORT": str(port), "HUMANAV_API__TOKEN": token,
               "HUMANAV_API__DATA_DIR": str(Path(tmp) / "data"), "HUMANAV_LOG_LEVEL": "WARNING"}  # fmt: skip
        with Harness(env=env, log_dir=Path(tmp) / "logs") as h:
            h.start("api", timeout=90)
            stop = threading.Event()

            def poses() -> None:
                seq = 0
                while not stop.is_set():
                    h.publish(h.keys.pose, Pose(seq=seq, x_m=start.x, y_m=start.y, theta_rad=0.0))
                    seq += 1
                    stop.wait(0.1)

            t = threading.Thread(target=poses, daemon=True)
            t.start()
            missions = h.collect(h.keys.mission, Mission)
            base = f"http://127.0.0.1:{port}"
            lat: list[float] = []
            errors: list[str] = []
            with httpx.Client(base_url=base, headers={"Authorization": f"Bearer {token}"}, timeout=30) as client:
                # warm-up: pose known, map + behavioural map loaded
                deadline = time.monotonic() + 30
                while True:
                    st = client.get("/robots/walker1/status").json()
                    if st.get("pose") or time.monotonic() > deadline:
                        break
                    time.sleep(0.05)
                goals = [p.name for p in places[1:]]
                planner = wait_planner(h)  # the api warms its route planner in the background after start
                built: list[str] = []

                def say_built(m: str) -> None:
                    built.append(m)
                    (say or (lambda _m: print(_m, file=sys.stderr)))(m)

                t0 = time.perf_counter()
                r = ensure_bmap(client, "walker1", {"place": goals[0], "map_id": map_name}, say=say_built)
                first_ms = None if built else round((time.perf_counter() - t0) * 1000.0, 2)
                if r.status_code != 201:
                    raise ReliabilityError(f"warm-up destination failed: {r.status_code} {r.text[:300]}")
                missions.wait_for(lambda m: m.mission_id == r.json()["mission_id"], timeout=10)
                for i in range(requests):
                    goal = goals[i % len(goals)]
                    n0 = len(missions.items)
                    t0 = time.perf_counter()
                    r = client.post("/robots/walker1/destination", json={"place": goal, "map_id": map_name})
                    if r.status_code != 201:
                        errors.append(f"{r.status_code} {r.text[:200]}")
                        continue
                    mid = r.json()["mission_id"]
                    missions.wait_for(lambda m, mid=mid: m.mission_id == mid, timeout=10, since=n0)
                    lat.append((time.perf_counter() - t0) * 1000.0)
            stop.set()
            t.join(1)
    return {
        "destination_to_mission_ms_p99": round(_percentile(lat, 99), 2),
        "destination_to_mission_ms_p50": round(_percentile(lat, 50), 2),
        "destination_to_mission_ms_max": round(max(lat), 2) if lat else None,
        "requests": requests,
        "ok": len(lat),
        "errors": errors[:5],
        "map": map_name,
        "goal_ms": 100,
        "first_destination_ms": first_ms,  # the first destination after start (planner warmed); None: a bmap was built
        "planner_warmup": planner,
    }
