"""The API under concurrent clients (``humanav bench load``, tests/faults/test_load.py): :func:`api_load`
drives it with httpx async clients, :func:`run_load` starts a throw-away API process and loads it."""

from __future__ import annotations

import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from services.reliability.common import api_env


def api_load(base_url: str, token: str, *, robot_id: str = "walker1", clients: int = 50, seconds: float = 30.0,
             destination_every: int = 10, places: Sequence[str] = ("east", "north"), map_id: str = "cross") -> dict[str, Any]:
    """``clients`` concurrent clients for ``seconds``: GET status, and every ``destination_every``-th request of a
    client a POST destination (0 = none). Errors = transport errors and any status ≥ 400."""
    import asyncio

    import httpx
    import numpy as np

    lat: dict[str, list[float]] = {"status": [], "destination": []}
    errors: list[str] = []
    counts = {"status": 0, "destination": 0}

    async def client(i: int, c: httpx.AsyncClient, stop_at: float) -> None:
        n = 0
        while time.monotonic() < stop_at:
            n += 1
            kind = "destination" if destination_every and (n + i) % destination_every == 0 else "status"
            t0 = time.perf_counter()
            try:
                if kind == "status":
                    r = await c.get(f"/robots/{robot_id}/status")
                else:
                    place = places[(n + i) % len(places)]
                    r = await c.post(f"/robots/{robot_id}/destination", json={"place": place, "map_id": map_id},
                                     headers={"Authorization": f"Bearer {token}"})  # fmt: skip
                ok = r.status_code < 400
                if not ok:
                    errors.append(f"{kind} {r.status_code}: {r.text[:160]}")
            except httpx.HTTPError as exc:
                errors.append(f"{kind} {type(exc).__name__}: {exc}"[:200])
                ok = False
            counts[kind] += 1
            if ok:
                lat[kind].append((time.perf_counter() - t0) * 1000.0)

    async def main() -> float:
        limits = httpx.Limits(max_connections=clients, max_keepalive_connections=clients)
        async with httpx.AsyncClient(base_url=base_url, timeout=30.0, limits=limits) as c:
            t0 = time.monotonic()
            await asyncio.gather(*(client(i, c, t0 + seconds) for i in range(clients)))
            return time.monotonic() - t0

    wall = asyncio.run(main())

    def pct(v: list[float], q: float) -> float | None:
        return round(float(np.percentile(v, q)), 2) if v else None

    total = counts["status"] + counts["destination"]
    return {
        "clients": clients, "seconds": round(wall, 2), "requests": total, "errors": len(errors),
        "error_examples": sorted(set(errors))[:5], "rps": round(total / wall, 1),
        "status": {"requests": counts["status"], "p50_ms": pct(lat["status"], 50), "p99_ms": pct(lat["status"], 99),
                   "max_ms": round(max(lat["status"]), 2) if lat["status"] else None},
        "destination": {"requests": counts["destination"], "p50_ms": pct(lat["destination"], 50),
                        "p99_ms": pct(lat["destination"], 99),
                        "max_ms": round(max(lat["destination"]), 2) if lat["destination"] else None},
    }  # fmt: skip


def run_load(*, clients: int, seconds: float, destination_every: int, log_dir: Path | None = None,
             say: Callable[[str], None] | None = None) -> dict[str, Any]:  # fmt: skip
    """The API process alone (a pose published at 10 Hz, a warm-up destination) under :func:`api_load`."""
    import httpx

    from services.harness import Harness
    from shared.bus.messages import Pose

    say = say or (lambda m: None)
    with tempfile.TemporaryDirectory(prefix="humanav-load-") as tmp_s:
        tmp = Path(tmp_s)
        api_environ, port, token = api_env(tmp)
        with Harness(env={"HUMANAV_LOG_LEVEL": "WARNING", **api_environ}, log_dir=log_dir or tmp / "logs") as h:
            h.start("api", timeout=180)
            stop = threading.Event()

            def poses() -> None:
                seq = 0
                while not stop.is_set():
                    h.publish(h.keys.pose, Pose(seq=seq, x_m=2.0, y_m=10.0, theta_rad=0.0))
                    seq += 1
                    stop.wait(0.1)

            t = threading.Thread(target=poses, daemon=True)
            t.start()
            base = f"http://127.0.0.1:{port}"
            dest_note = None
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline:
                if httpx.get(f"{base}/robots/walker1/status", timeout=10).json().get("pose"):
                    break
                time.sleep(0.1)
            if destination_every:
                r = httpx.post(f"{base}/robots/walker1/destination", json={"place": "east", "map_id": "cross"},
                               headers={"Authorization": f"Bearer {token}"}, timeout=60)  # fmt: skip
                if r.status_code != 201:
                    dest_note = f"warm-up destination failed: {r.status_code} {r.text[:300]}"
                    say(dest_note)
            say(f"{clients} clients for {seconds:.0f} s")
            res = api_load(base, token, clients=clients, seconds=seconds, destination_every=destination_every)
            stop.set()
            t.join(2)
            res["api_alive"] = h.child("api").alive()
    res["destination_warmup"] = dest_note or "ok"
    return res
