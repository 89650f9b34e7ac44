"""Data safety (``humanav bench datasafety``, tests/faults/test_datasafety.py): kill -9 of the API
(:func:`api_kill_trials`) and of a behavioural-map build (:func:`build_kill_trials`) at random moments; the
store must stay consistent (:func:`verify_store` against a :class:`StoreSnapshot` taken before) and every
earlier map and artefact intact."""

from __future__ import annotations

import contextlib
import hashlib
import json
import signal
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from services.reliability.common import ReliabilityError


def _sha(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


@dataclass
class StoreSnapshot:
    maps: dict[str, tuple[str, str, str]]  # id → (content_hash, file, sha256 of the file)
    artefacts: dict[str, tuple[str, str, str]]  # id → (map_id, path, sha256 of the file)
    active: dict[str, str | None]

    @classmethod
    def take(cls, data_dir: Path) -> StoreSnapshot:
        """Read the registry without recovery (safe while the API runs: SQLite WAL readers)."""
        from services.api.store import Store

        s = Store(data_dir, recover=False)
        try:
            maps = {m.id: (m.content_hash, m.file, _sha(s.root / m.file)) for m in s.list_maps()}
            arts = {}
            for mid in maps:
                for a in s.list_artefacts(mid):
                    arts[a.id] = (a.map_id, a.path, _sha(s.root / a.path))
            active = {m.id: m.active_bmap_id for m in s.list_maps()}
        finally:
            s.close()
        return cls(maps, arts, active)


def verify_store(data_dir: Path, before: StoreSnapshot, *, mutable_maps: Iterable[str] = (),
                 recover: bool = True) -> list[str]:  # fmt: skip
    """Problems after a kill: Store.check() invariants, plus every earlier map (not in ``mutable_maps``) and
    every earlier artefact still registered with byte-identical files."""
    from services.api.store import Store

    s = Store(data_dir, recover=recover)
    try:
        problems = list(s.check())
        maps = {m.id: m for m in s.list_maps()}
        mutable = set(mutable_maps)
        for mid, (h, file, sha) in before.maps.items():
            if mid in mutable:
                continue
            m = maps.get(mid)
            if m is None:
                problems.append(f"earlier map {mid} lost")
            elif m.content_hash != h or m.file != file or _sha(s.root / m.file) != sha:
                problems.append(f"earlier map {mid} changed")
        for aid, (mid, path, sha) in before.artefacts.items():
            if mid in mutable and mid not in maps:
                continue
            try:
                a = s.get_artefact(aid)
            except Exception:  # noqa: BLE001
                problems.append(f"earlier artefact {aid} lost")
                continue
            p = s.root / a.path
            if a.path != path or not p.is_file() or _sha(p) != sha:
                problems.append(f"earlier artefact {aid} changed or missing")
        for mid, m in maps.items():
            if m.active_bmap_id is not None:
                with contextlib.suppress(Exception):
                    s.get_artefact(m.active_bmap_id, mid)
                    continue
                problems.append(f"map {mid}: active behavioural map {m.active_bmap_id} not registered for it")
        for j in s.list_jobs():
            if recover and j.state in ("queued", "running"):
                problems.append(f"job {j.id} still {j.state} after recovery")
    finally:
        s.close()
    return problems


def geojson_variant(i: int, vertices: int = 2000) -> bytes:
    """A valid GeoJSON map (the cross map, boundary subdivided to ``vertices`` points, a name of its own)."""
    from shared import maps as map_io
    from shared.maps.loading import load_map

    gj = map_io.to_geojson(load_map("cross"))
    wall = next(f for f in gj["features"] if f["properties"].get("kind") == "wall")
    ring = wall["geometry"]["coordinates"][0]
    per = max(1, vertices // max(1, len(ring) - 1))
    fine = []
    for (x0, y0), (x1, y1) in zip(ring, ring[1:], strict=False):
        for k in range(per):
            t = k / per
            fine.append([x0 + t * (x1 - x0), y0 + t * (y1 - y0)])
    fine.append(ring[0])
    wall["geometry"]["coordinates"][0] = fine
    gj["name"] = f"safety{i}"
    return json.dumps(gj).encode()


def _multipart(data: bytes, map_id: str | None = None, filename: str = "map.geojson") -> tuple[bytes, str]:
    """A multipart body for POST/PUT /maps: the file, and the ``map_id`` form field when given."""
    parts = [f'--B\r\nContent-Disposition: form-data; name="file"; filename="{filename}"\r\n\r\n'.encode() + data]
    if map_id is not None:
        parts.append(f'--B\r\nContent-Disposition: form-data; name="map_id"\r\n\r\n{map_id}'.encode())
    return b"\r\n".join(parts) + b"\r\n--B--\r\n", "multipart/form-data; boundary=B"


def _safety_api_env(tmp: Path, extra: dict[str, str] | None = None) -> tuple[Path, int, str, dict[str, str], dict[str, str]]:
    """Data dir, port, base URL, auth header and environment of an API process for the kill -9 trials
    (small behavioural-map builds so a build job is killable mid-way)."""
    from services.launcher import free_port

    data_dir = tmp / "data"
    port = free_port()
    token = "safety-token"
    env = {"HUMANAV_API__PORT": str(port), "HUMANAV_API__TOKEN": token, "HUMANAV_API__DATA_DIR": str(data_dir),
           "HUMANAV_LOG_LEVEL": "WARNING", "HUMANAV_BMAP__MAX_PATHS": "150", "HUMANAV_BMAP__MAX_ROUNDS": "1",
           **(extra or {})}  # fmt: skip
    return data_dir, port, f"http://127.0.0.1:{port}", {"Authorization": f"Bearer {token}"}, env


def api_kill_trials(trials: int, *, seed: int = 0, max_delay_s: float = 1.5, tmp: Path,
                    log: Callable[[str], None] | None = None) -> dict[str, Any]:  # fmt: skip
    """kill -9 of the real api process at random moments during mutating requests (upload, replace, patch,
    delete, destination, build start); after each kill the store (opened with recovery, as the next API start
    would) must be consistent with every earlier map and artefact intact, and the restarted API must serve."""
    import random

    import httpx

    from services.harness import Harness
    from shared.bus.messages import Pose

    log = log or (lambda s: None)
    rng = random.Random(seed)
    data_dir, port, base, auth, env = _safety_api_env(tmp, {"HUMANAV_API__POSE_MAX_AGE_S": "0"})
    ops = ("upload", "replace", "patch", "delete", "destination", "build")
    out: dict[str, Any] = {"trials": 0, "inconsistent": 0, "problems": [], "ops": {}, "api_restart_failures": 0,
                           "kill_delays_s": []}  # fmt: skip
    with Harness(env=env, log_dir=tmp / "logs") as h:
        stop = threading.Event()

        def poses() -> None:
            seq = 0
            while not stop.is_set():
                with contextlib.suppress(Exception):
                    h.publish(h.keys.pose, Pose(seq=seq, x_m=2.0, y_m=10.0, theta_rad=0.0))
                seq += 1
                stop.wait(0.1)

        pt = threading.Thread(target=poses, daemon=True)
        pt.start()
        try:
            h.start("api", timeout=120)
            # the keeper map: never touched by the trials, must survive every kill
            body, ctype = _multipart(geojson_variant(0), "keeper")
            httpx.post(f"{base}/maps", content=body, headers={**auth, "Content-Type": ctype}, timeout=60).raise_for_status()
            victims: list[str] = []
            for i in range(trials):
                op = rng.choice(ops)
                if op in ("replace", "patch", "delete") and not victims:
                    op = "upload"
                target = None
                t = None
                result: list[Any] = []
                before = StoreSnapshot.take(data_dir)
                if op == "upload":
                    target = f"victim{i}"
                    body, ctype = _multipart(geojson_variant(i + 1), target)
                    fn = lambda b=body, c=ctype: httpx.post(f"{base}/maps", content=b,  # noqa: E731
                                                            headers={**auth, "Content-Type": c}, timeout=60)
                elif op == "replace":
                    target = rng.choice(victims)
                    body, ctype = _multipart(geojson_variant(100 + i))
                    fn = lambda b=body, c=ctype, m=target: httpx.put(f"{base}/maps/{m}", content=b,  # noqa: E731
                                                                     headers={**auth, "Content-Type": c}, timeout=60)
                elif op == "patch":
                    target = rng.choice(victims)
                    fn = lambda m=target, k=i: httpx.patch(  # noqa: E731
                        f"{base}/maps/{m}", json={"places": [{"name": f"p{k}", "x": 10.0, "y": 10.0}]}, headers=auth, timeout=60)
                elif op == "delete":
                    target = rng.choice(victims)
                    fn = lambda m=target: httpx.delete(f"{base}/maps/{m}", headers=auth, timeout=60)  # noqa: E731
                elif op == "destination":
                    fn = lambda: httpx.post(f"{base}/robots/walker1/destination", json={"place": "east", "map_id": "cross"},  # noqa: E731
                                            headers=auth, timeout=60)
                else:
                    target = rng.choice(victims) if victims and rng.random() < 0.5 else "keeper2"
                    if target == "keeper2" and "keeper2" not in before.maps:
                        b2, c2 = _multipart(geojson_variant(999), "keeper2")
                        httpx.post(f"{base}/maps", content=b2, headers={**auth, "Content-Type": c2}, timeout=60)
                        before = StoreSnapshot.take(data_dir)
                    fn = lambda m=target: httpx.post(f"{base}/maps/{m}/behavioural-maps", json={"seed": 1}, headers=auth,  # noqa: E731
                                                     timeout=60)

                def call(f: Callable[[], Any] = fn, out: list[Any] = result) -> None:
                    try:
                        out.append(f().status_code)
                    except httpx.HTTPError as exc:
                        out.append(type(exc).__name__)

                t = threading.Thread(target=call, daemon=True)
                t.start()
                delay = rng.uniform(0.0, max_delay_s if op != "build" else 6.0)
                time.sleep(delay)
                h.stack.signal("api", signal.SIGKILL)
                t.join(30)
                h.stack.stop("api")
                time.sleep(0.2)  # a build worker notices its parent's death within 0.5 s
                _wait_jobs_dead(data_dir)
                mutable = {target} if target else set()
                problems = verify_store(data_dir, before, mutable_maps=mutable)
                out["trials"] += 1
                out["ops"][op] = out["ops"].get(op, 0) + 1
                out["kill_delays_s"].append(round(delay, 3))
                if problems:
                    out["inconsistent"] += 1
                    out["problems"].extend(f"trial {i} ({op} {target}): {p}" for p in problems[:3])
                log(f"api kill {i}: {op} {target or ''} after {delay:.2f} s → {result[0] if result else 'killed'}; "
                    f"{'OK' if not problems else problems[:2]}")  # fmt: skip
                try:
                    h.start("api", timeout=120)
                    maps = {m["id"] for m in httpx.get(f"{base}/maps", timeout=30).json()}
                    if not set(before.maps) - mutable <= maps:
                        lost = sorted(set(before.maps) - mutable - maps)
                        out["problems"].append(f"trial {i}: restarted API does not list {lost}")
                        out["inconsistent"] += 1
                    victims = sorted(m for m in maps if m.startswith("victim"))
                except Exception as exc:  # noqa: BLE001
                    out["api_restart_failures"] += 1
                    out["problems"].append(f"trial {i}: API restart failed: {exc}"[:300])
                    h.stack.stop("api")
                    h.start("api", timeout=120)
        finally:
            stop.set()
            pt.join(2)
    return out


def _wait_jobs_dead(data_dir: Path, timeout: float = 5.0) -> None:
    """Build workers exit by themselves when the API dies; wait for that (kill them after ``timeout``)."""
    import psutil

    from services.api.store import Store

    s = Store(data_dir, recover=False)
    try:
        pids = [j.pid for j in s.list_jobs() if j.pid and j.state in ("queued", "running")]
    finally:
        s.close()
    deadline = time.monotonic() + timeout
    for pid in pids:
        with contextlib.suppress(psutil.Error):
            p = psutil.Process(pid)
            if "services.api.jobs" not in " ".join(p.cmdline()):
                continue
            with contextlib.suppress(psutil.TimeoutExpired):
                p.wait(max(0.0, deadline - time.monotonic()))
                continue
            p.kill()
            p.wait(5)


def build_kill_trials(trials: int, *, seed: int = 0, tmp: Path, log: Callable[[str], None] | None = None,
                      max_delay_s: float | None = None) -> dict[str, Any]:  # fmt: skip
    """kill -9 of a behavioural-map build process at random moments, the API running: the job ends failed (or
    done, when the kill came after the commit), the API keeps serving, the store stays consistent and every
    earlier artefact is intact; a first uninterrupted build gives the earlier artefact and the build time."""
    import random

    import httpx
    import psutil

    from services.api.store import Store
    from services.harness import Harness

    log = log or (lambda s: None)
    rng = random.Random(seed)
    data_dir, port, base, auth, env = _safety_api_env(tmp)
    out: dict[str, Any] = {"trials": 0, "inconsistent": 0, "problems": [], "killed_running": 0, "completed_before_kill": 0,
                           "api_died": 0, "kill_delays_s": []}  # fmt: skip
    mid = "cross"

    def job(jid: str) -> dict[str, Any]:
        return httpx.get(f"{base}/maps/{mid}/behavioural-maps/jobs/{jid}", timeout=30).json()  # type: ignore[no-any-return]

    def wait_final(jid: str, timeout: float) -> dict[str, Any]:
        deadline = time.monotonic() + timeout
        while True:
            j = job(jid)
            if j["state"] in ("done", "failed", "cancelled") or time.monotonic() > deadline:
                return j
            time.sleep(0.1)

    with Harness(env=env, log_dir=tmp / "logs") as h:
        h.start("api", timeout=120)
        t0 = time.monotonic()
        r = httpx.post(f"{base}/maps/{mid}/behavioural-maps", json={"seed": 0, "workers": 1}, headers=auth, timeout=60)
        r.raise_for_status()
        first = wait_final(r.json()["id"], 600)
        build_s = time.monotonic() - t0
        if first["state"] != "done":
            raise ReliabilityError(f"the reference build did not finish: {first}")
        out["build_s"] = round(build_s, 2)
        hi = max_delay_s if max_delay_s is not None else build_s * 1.1
        log(f"reference build {first['artefact_id']} in {build_s:.1f} s; kills in [0, {hi:.1f}] s")
        for i in range(trials):
            before = StoreSnapshot.take(data_dir)
            r = httpx.post(f"{base}/maps/{mid}/behavioural-maps", json={"seed": i + 1, "workers": 1}, headers=auth, timeout=60)
            if r.status_code != 202:
                out["problems"].append(f"trial {i}: build start {r.status_code} {r.text[:200]}")
                continue
            jid = r.json()["id"]
            delay = rng.uniform(0.0, hi)
            pid = None
            t_start = time.monotonic()
            while pid is None and time.monotonic() - t_start < 10:
                s = Store(data_dir, recover=False)
                try:
                    pid = s.get_job(jid).pid
                finally:
                    s.close()
                if pid is None:
                    time.sleep(0.02)
            time.sleep(max(0.0, t_start + delay - time.monotonic()))
            killed = False
            with contextlib.suppress(psutil.Error, TypeError):
                p = psutil.Process(pid)  # type: ignore[arg-type]
                kids = p.children(recursive=True)
                p.send_signal(signal.SIGKILL)
                killed = True
                for k in kids:  # the build's own process pool, if any
                    with contextlib.suppress(psutil.Error):
                        k.kill()
            j = wait_final(jid, 60)
            out["trials"] += 1
            out["kill_delays_s"].append(round(delay, 3))
            if j["state"] == "done":
                out["completed_before_kill"] += 1
            elif killed:
                out["killed_running"] += 1
            if not h.stack.children["api"].alive():
                out["api_died"] += 1
            problems = verify_store(data_dir, before, recover=False)
            if j["state"] not in ("done", "failed"):
                problems.append(f"job {jid} ended {j['state']}")
            if j["state"] == "done":
                with contextlib.suppress(Exception):
                    from shared.bmap.artefact import BehaviouralMap

                    s = Store(data_dir, recover=False)
                    try:
                        a = s.get_artefact(j["artefact_id"])
                        BehaviouralMap.load(s.root / a.path)
                    except Exception as exc:  # noqa: BLE001
                        problems.append(f"finished artefact {j['artefact_id']} does not load: {exc}")
                    finally:
                        s.close()
            if problems:
                out["inconsistent"] += 1
                out["problems"].extend(f"trial {i}: {p}" for p in problems[:3])
            log(f"build kill {i}: after {delay:.2f} s → job {j['state']}; {'OK' if not problems else problems[:2]}")
        # the API still builds after all that
        r = httpx.post(f"{base}/maps/{mid}/behavioural-maps", json={"seed": 999, "workers": 1}, headers=auth, timeout=60)
        last = wait_final(r.json()["id"], 600) if r.status_code == 202 else {"state": f"HTTP {r.status_code}"}
        out["build_after_trials"] = last["state"]
        h.stack.stop("api")
        problems = verify_store(data_dir, StoreSnapshot.take(data_dir), recover=True)
        if problems:
            out["inconsistent"] += 1
            out["problems"].extend(f"final recovery: {p}" for p in problems[:3])
    return out


def summarise_datasafety(api: Mapping[str, Any] | None, build: Mapping[str, Any] | None) -> dict[str, Any]:
    res: dict[str, Any] = {}
    if api is not None:
        res["api_kill"] = {k: v for k, v in api.items() if k != "kill_delays_s"}
    if build is not None:
        res["build_kill"] = {k: v for k, v in build.items() if k != "kill_delays_s"}
    res["consistent"] = all((d or {}).get("inconsistent", 0) == 0 for d in (api, build))
    return res


def run_datasafety(trials: int, *, seed: int = 0, only: Literal["api", "build"] | None = None,
                   log: Callable[[str], None] | None = None) -> dict[str, Any]:  # fmt: skip
    """Both kinds of kill trials (or ``only`` one), ``trials`` each, in a temporary directory; summarised."""
    import tempfile

    api = build = None
    with tempfile.TemporaryDirectory(prefix="humanav-datasafety-") as tmp:
        if only in (None, "api"):
            api = api_kill_trials(trials, seed=seed, tmp=Path(tmp) / "api", log=log)
        if only in (None, "build"):
            build = build_kill_trials(trials, seed=seed, tmp=Path(tmp) / "build", log=log)
    res = summarise_datasafety(api, build)
    res["trials"] = trials
    return res
