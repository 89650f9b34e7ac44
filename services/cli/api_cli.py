"""``humanav bench api``: HTTP destination → Mission on the bus, through real processes.

Starts a router and the api service (``services.harness.Harness``), publishes a Pose for the
robot (10 Hz), then times ``POST /robots/<id>/destination`` until a bus subscriber receives
the Mission, ``--requests`` times (goals alternate between the map's places).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any


def register(sub: argparse._SubParsersAction) -> None:
    """No top-level command (the API runs as ``humanav run api``)."""


def register_bench(bench_sub: argparse._SubParsersAction) -> None:
    p = bench_sub.add_parser("api", help="destination → mission latency through the real api process (p50/p99 ms)")
    p.add_argument("--requests", type=int, default=100, help="number of destinations (default 100)")
    p.add_argument("--map", default="cross", help="bundled map to plan on (default cross)")
    p.add_argument("--json", action="store_true", help="print JSON as the last line")
    p.set_defaults(func=cmd_bench_api)


def ensure_bmap(client: Any, robot_id: str, body: dict[str, Any], timeout: float = 300.0) -> Any:
    """POST a destination; when the map has no usable behavioural map (409 no_bmap / stale_bmap,
    e.g. the shipped one was built with another classifier) build one through the API and retry."""
    r = client.post(f"/robots/{robot_id}/destination", json=body)
    if r.status_code != 409 or r.json().get("kind") not in ("no_bmap", "stale_bmap"):
        return r
    map_id = body.get("map_id") or client.get(f"/robots/{robot_id}/status").json()["map_id"]
    print(f"{r.json()['detail']}\nbuilding a behavioural map of {map_id} first", file=sys.stderr)
    job = client.post(f"/maps/{map_id}/behavioural-maps", json={"workers": 1}).json()
    deadline = time.monotonic() + timeout
    while True:
        j = client.get(f"/maps/{map_id}/behavioural-maps/jobs/{job['id']}").json()
        if j["state"] in ("done", "failed", "cancelled"):
            break
        if time.monotonic() > deadline:
            break
        time.sleep(0.2)
    return client.post(f"/robots/{robot_id}/destination", json=body)


def _percentile(values: list[float], q: float) -> float:
    import numpy as np

    return float(np.percentile(np.asarray(values), q)) if values else float("nan")


def cmd_bench_api(args: argparse.Namespace) -> int:
    import httpx

    from services.cli import CLIError
    from services.harness import Harness
    from services.launcher import LaunchError, free_port
    from shared.maps.loading import load_map
    from shared.bus.messages import Mission, Pose

    if args.requests < 1:
        raise CLIError("--requests must be at least 1")
    fmap = load_map(args.map)
    places = [p for p in fmap.places]
    if len(places) < 2:
        raise CLIError(f"map {args.map!r} needs two named places for the bench")
    start = places[0]
    port = free_port()
    token = "bench-token"
    with tempfile.TemporaryDirectory(prefix="humanav-bench-api-") as tmp:
        env = {"HUMANAV_API__PORT": str(port), "HUMANAV_API__TOKEN": token,
               "HUMANAV_API__DATA_DIR": str(Path(tmp) / "data"), "HUMANAV_LOG_LEVEL": "WARNING"}
        try:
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
                    r = ensure_bmap(client, "walker1", {"place": goals[0], "map_id": args.map})
                    if r.status_code != 201:
                        raise CLIError(f"warm-up destination failed: {r.status_code} {r.text[:300]}")
                    missions.wait_for(lambda m: m.mission_id == r.json()["mission_id"], timeout=10)
                    for i in range(args.requests):
                        goal = goals[i % len(goals)]
                        n0 = len(missions.items)
                        t0 = time.perf_counter()
                        r = client.post("/robots/walker1/destination", json={"place": goal, "map_id": args.map})
                        if r.status_code != 201:
                            errors.append(f"{r.status_code} {r.text[:200]}")
                            continue
                        mid = r.json()["mission_id"]
                        missions.wait_for(lambda m, mid=mid: m.mission_id == mid, timeout=10, since=n0)
                        lat.append((time.perf_counter() - t0) * 1000.0)
                stop.set()
                t.join(1)
        except LaunchError as exc:
            raise CLIError(str(exc)) from exc
    result: dict[str, Any] = {
        "destination_to_mission_ms_p99": round(_percentile(lat, 99), 2),
        "destination_to_mission_ms_p50": round(_percentile(lat, 50), 2),
        "destination_to_mission_ms_max": round(max(lat), 2) if lat else None,
        "requests": args.requests,
        "ok": len(lat),
        "errors": errors[:5],
        "map": args.map,
        "goal_ms": 100,
    }
    if not args.json:
        print(f"destination → mission: p50 {result['destination_to_mission_ms_p50']} ms, "
              f"p99 {result['destination_to_mission_ms_p99']} ms over {len(lat)} requests", file=sys.stderr)
    print(json.dumps(result))
    return 0 if lat and not errors else 1
