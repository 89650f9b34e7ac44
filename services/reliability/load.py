"""The API under concurrent clients (``humanav bench load``, tests/faults/test_load.py).

:func:`api_load` drives a server with httpx async clients (HTTP keep-alive, one connection per client),
in one or several client processes (``procs``: 50 clients in one Python process on a small machine measure
the client as much as the server). :func:`run_load` starts a throw-away API process and loads it, and
measures the *floor* in the same run: a bare FastAPI app (:func:`bare_app`: one trivial JSON route, served
exactly like the API: uvicorn, h11, asyncio loop, one process) loaded by the same clients for the same time,
so the API's figures come with the ratio to what this machine, server stack and client can do at best."""

from __future__ import annotations

import contextlib
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from services.reliability.common import api_env


class _RawHttp:
    """A minimal HTTP/1.1 keep-alive client on asyncio streams (one connection): the load generator's default,
    ~ 3x cheaper per request than httpx (whose cost would otherwise be measured instead of the server's).
    Bodies are read by Content-Length (the API's JSON answers all have one)."""

    def __init__(self, host: str, port: int) -> None:
        self.host, self.port = host, port
        self.reader: Any = None
        self.writer: Any = None

    async def request(self, method: str, path: str, body: bytes = b"", headers: str = "") -> tuple[int, bytes]:
        import asyncio

        if self.writer is None:
            self.reader, self.writer = await asyncio.open_connection(self.host, self.port)
        head = f"{method} {path} HTTP/1.1\r\nHost: {self.host}:{self.port}\r\n{headers}"
        if body or method == "POST":
            head += f"Content-Type: application/json\r\nContent-Length: {len(body)}\r\n"
        try:
            self.writer.write(head.encode() + b"\r\n" + body)
            raw = await self.reader.readuntil(b"\r\n\r\n")
            lines = raw.decode("latin-1").split("\r\n")
            code = int(lines[0].split(" ", 2)[1])
            hdrs = {k.strip().lower(): v.strip() for k, _, v in (h.partition(":") for h in lines[1:] if h)}
            if "content-length" not in hdrs:
                raise ConnectionError(f"no content-length in the answer to {method} {path}")
            data = await self.reader.readexactly(int(hdrs["content-length"]))
            if hdrs.get("connection", "").lower() == "close":
                await self.close()
            return code, data
        except BaseException:
            await self.close()
            raise

    async def close(self) -> None:
        if self.writer is not None:
            w, self.writer, self.reader = self.writer, None, None
            w.close()
            with contextlib.suppress(Exception):
                await w.wait_closed()


def _load_worker(base_url: str, token: str, robot_id: str, clients: int, first: int, seconds: float,
                 destination_every: int, places: Sequence[str], map_id: str, client_kind: str) -> dict[str, Any]:  # fmt: skip
    """Clients ``first`` … ``first + clients - 1`` for ``seconds``: raw latencies (ms), counts, errors, wall."""
    import asyncio
    import json
    from urllib.parse import urlsplit

    import httpx

    lat: dict[str, list[float]] = {"status": [], "destination": []}
    errors: list[str] = []
    counts = {"status": 0, "destination": 0}
    auth = {"Authorization": f"Bearer {token}"}
    url = urlsplit(base_url)
    status_path = f"/robots/{robot_id}/status"
    dest_path = f"/robots/{robot_id}/destination"

    async def one(c: Any, kind: str, place: str) -> tuple[int, str]:
        if client_kind == "raw":
            if kind == "status":
                code, data = await c.request("GET", status_path)
            else:
                body = json.dumps({"place": place, "map_id": map_id}).encode()
                code, data = await c.request("POST", dest_path, body, f"Authorization: Bearer {token}\r\n")
            return code, data[:160].decode("utf-8", "replace")
        if kind == "status":
            r = await c.get(status_path)
        else:
            r = await c.post(dest_path, json={"place": place, "map_id": map_id}, headers=auth)
        return r.status_code, r.text[:160]

    async def client(i: int, c: Any, stop_at: float) -> None:
        n = 0
        while time.monotonic() < stop_at:
            n += 1
            kind = "destination" if destination_every and (n + i) % destination_every == 0 else "status"
            t0 = time.perf_counter()
            try:
                code, text = await one(c, kind, places[(n + i) % len(places)])
                ok = code < 400
                if not ok:
                    errors.append(f"{kind} {code}: {text}")
            except (httpx.HTTPError, OSError, asyncio.IncompleteReadError, asyncio.LimitOverrunError, ValueError) as exc:
                errors.append(f"{kind} {type(exc).__name__}: {exc}"[:200])
                ok = False
            counts[kind] += 1
            if ok:
                lat[kind].append((time.perf_counter() - t0) * 1000.0)

    async def main() -> float:
        # one connection per client, kept alive. With httpx: one AsyncClient each, since httpcore's pool checks
        # every connection of the pool on each request (one pool shared by 50 clients: ~ 2/3 of the client's time)
        if client_kind == "raw":
            cs: list[Any] = [_RawHttp(url.hostname or "127.0.0.1", url.port or 80) for _ in range(clients)]
        else:
            limits = httpx.Limits(max_connections=1, max_keepalive_connections=1)
            cs = [httpx.AsyncClient(base_url=base_url, timeout=30.0, limits=limits) for _ in range(clients)]
        try:
            t0 = time.monotonic()
            await asyncio.gather(*(client(first + i, c, t0 + seconds) for i, c in enumerate(cs)))
            return time.monotonic() - t0
        finally:
            for c in cs:
                await (c.close() if client_kind == "raw" else c.aclose())

    wall = asyncio.run(main())
    return {"lat": lat, "errors": errors, "counts": counts, "wall": wall}


def _summary(parts: list[dict[str, Any]], clients: int, procs: int) -> dict[str, Any]:
    import numpy as np

    lat: dict[str, list[float]] = {"status": [], "destination": []}
    counts = {"status": 0, "destination": 0}
    errors: list[str] = []
    for p in parts:
        for k in lat:
            lat[k] += p["lat"][k]
            counts[k] += p["counts"][k]
        errors += p["errors"]
    wall = max(p["wall"] for p in parts)

    def pct(v: list[float], q: float) -> float | None:
        return round(float(np.percentile(v, q)), 2) if v else None

    def kind(k: str) -> dict[str, Any]:
        return {"requests": counts[k], "p50_ms": pct(lat[k], 50), "p99_ms": pct(lat[k], 99),
                "max_ms": round(max(lat[k]), 2) if lat[k] else None}  # fmt: skip

    total = counts["status"] + counts["destination"]
    return {
        "clients": clients, "client_procs": procs, "seconds": round(wall, 2), "requests": total, "errors": len(errors),
        "error_examples": sorted(set(errors))[:5], "rps": round(total / wall, 1),
        "status": kind("status"), "destination": kind("destination"),
    }  # fmt: skip


def api_load(base_url: str, token: str, *, robot_id: str = "walker1", clients: int = 50, seconds: float = 30.0,
             destination_every: int = 10, places: Sequence[str] = ("east", "north"), map_id: str = "cross",
             procs: int = 1, client: str = "raw") -> dict[str, Any]:  # fmt: skip
    """``clients`` concurrent clients for ``seconds`` (spread over ``procs`` client processes): GET status, and
    every ``destination_every``-th request of a client a POST destination (0 = none). Errors = transport errors
    and any status ≥ 400. ``client``: "raw" (:class:`_RawHttp`) or "httpx" (an httpx.AsyncClient per client)."""
    if client not in ("raw", "httpx"):
        raise ValueError(f"client must be 'raw' or 'httpx', not {client!r}")
    procs = max(1, min(procs, clients))
    args = (base_url, token, robot_id)
    rest = (seconds, destination_every, tuple(places), map_id, client)
    if procs == 1:
        return {**_summary([_load_worker(*args, clients, 0, *rest)], clients, 1), "client": client}
    import concurrent.futures
    import multiprocessing

    split = [clients // procs + (1 if i < clients % procs else 0) for i in range(procs)]
    firsts = [sum(split[:i]) for i in range(procs)]
    ctx = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(procs, mp_context=ctx) as ex:
        futs = [ex.submit(_load_worker, *args, n, f, *rest) for n, f in zip(split, firsts, strict=True)]
        parts = [f.result() for f in futs]
    return {**_summary(parts, clients, procs), "client": client}


def wait_planner(h: Any, timeout: float = 120.0) -> dict[str, Any]:
    """Wait until the api process reports its route planner warmed (``info['planner']`` of its ServiceStatus,
    services/api/service.py): {"planner": the last report, "waited_s": seconds waited} (an API without the
    report: planner None, nothing waited for)."""
    from services.harness import HarnessTimeout

    t0 = time.monotonic()
    try:
        st = h.status("api", timeout=timeout, pred=lambda m: m.info.get("planner", "ready") != "warming")
        planner = st.info.get("planner")
    except (HarnessTimeout, TimeoutError):
        planner = "warming (timed out)"
    return {"planner": planner, "waited_s": round(time.monotonic() - t0, 2)}


# ---------------------------------------------------------------------- the floor: a bare FastAPI app
def bare_app() -> Any:
    """One trivial JSON route at the status's path: what FastAPI + uvicorn + the client cost at the least."""
    from fastapi import FastAPI

    app = FastAPI(title="bare")

    @app.get("/robots/{robot_id}/status")
    async def status(robot_id: str) -> dict[str, Any]:
        return {"robot_id": robot_id, "ok": True}

    return app


def serve_bare(port: int) -> None:
    """Serve :func:`bare_app` as the api service serves its app (services/api/service.py: uvicorn in a thread)."""
    import uvicorn

    config = uvicorn.Config(bare_app(), host="127.0.0.1", port=port, log_level="warning", access_log=False,
                            lifespan="on", timeout_graceful_shutdown=1, loop="asyncio", http="h11")  # fmt: skip
    server = uvicorn.Server(config)
    t = threading.Thread(target=server.run, name="uvicorn", daemon=True)
    t.start()
    t.join()


def bare_floor(*, clients: int, seconds: float, procs: int = 1, client: str = "raw") -> dict[str, Any]:
    """Start :func:`serve_bare` in a process of its own and load it (status requests only)."""
    import httpx

    from services.launcher import free_port

    port = free_port()
    proc = subprocess.Popen([sys.executable, "-c", f"from services.reliability.load import serve_bare; serve_bare({port})"])
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                if httpx.get(f"{base}/robots/walker1/status", timeout=2).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"the bare FastAPI server did not start (exit {proc.poll()})")
            time.sleep(0.05)
        return api_load(base, "", clients=clients, seconds=seconds, destination_every=0, procs=procs, client=client)
    finally:
        proc.terminate()
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def run_load(*, clients: int, seconds: float, destination_every: int, log_dir: Path | None = None,
             say: Callable[[str], None] | None = None, procs: int = 1, client: str = "raw",
             floor: bool = True) -> dict[str, Any]:  # fmt: skip
    """The API process alone (a pose published at 10 Hz, a warm-up destination) under :func:`api_load`, then (``floor``)
    :func:`bare_floor` with the same clients: ``res["floor"]`` and ``res["vs_floor"]`` (API / floor)."""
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
            first_ms = None
            res_planner = wait_planner(h)
            if destination_every:
                t0 = time.perf_counter()
                r = httpx.post(f"{base}/robots/walker1/destination", json={"place": "east", "map_id": "cross"},
                               headers={"Authorization": f"Bearer {token}"}, timeout=60)  # fmt: skip
                first_ms = round((time.perf_counter() - t0) * 1000.0, 1)
                if r.status_code != 201:
                    dest_note = f"warm-up destination failed: {r.status_code} {r.text[:300]}"
                    say(dest_note)
            say(f"{clients} clients ({procs} client processes) for {seconds:.0f} s")
            res = api_load(base, token, clients=clients, seconds=seconds, destination_every=destination_every,
                           procs=procs, client=client)  # fmt: skip
            stop.set()
            t.join(2)
            res["api_alive"] = h.child("api").alive()
    res["destination_warmup"] = dest_note or "ok"
    res["first_destination_ms"] = first_ms  # the first after start, once the planner is warmed
    res["planner_warmup"] = res_planner
    if floor:
        say(f"floor: a bare FastAPI endpoint, the same {clients} clients for {seconds:.0f} s")
        f = bare_floor(clients=clients, seconds=seconds, procs=procs, client=client)
        res["floor"] = {k: f[k] for k in ("rps", "status", "errors", "client_procs", "client")}
        fs = f["status"]
        res["vs_floor"] = {
            "rps": round(res["rps"] / f["rps"], 3) if f["rps"] else None,
            "status_p50": round(res["status"]["p50_ms"] / fs["p50_ms"], 2) if fs["p50_ms"] and res["status"]["p50_ms"] else None,
            "status_p99": round(res["status"]["p99_ms"] / fs["p99_ms"], 2) if fs["p99_ms"] and res["status"]["p99_ms"] else None,
        }  # fmt: skip
    return res
