"""The API's embedded storage: a SQLite registry plus a data directory.

Layout of ``settings.api.data_dir``::

    registry.sqlite3              maps, artefacts, jobs, missions, meta (WAL, synchronous=FULL)
    maps/<map_id>/<hash>.geojson  one file per map version (content-addressed, never rewritten)
    bmaps/<artefact_id>/...       behavioural-map artefacts (written by build jobs)
    cache/                        derived PNGs (safe to delete)
    tmp/                          temporary files (cleared at start)

Atomicity: a file is written to a temporary name, flushed, fsync'ed and renamed into place
(the directory is fsync'ed too); only then does one SQLite transaction point the registry at
it. A kill -9 at any moment therefore leaves either the old or the new registry state: the
worst left-over is an unreferenced file, which :meth:`Store.recover` deletes at the next start.
:meth:`Store.check` verifies the invariants (every referenced file exists and parses to the
registered content hash).
"""

from __future__ import annotations

import contextlib
import json
import re
import secrets
import shutil
import sqlite3
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from shared.common import files
from shared.common.files import fsync_dir  # noqa: F401 - re-exported for the API's other modules
from shared.maps.model import FloorMap, MapError

ID_RE = re.compile(r"^[A-Za-z0-9_\-]{1,64}$")

SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS maps (
    id TEXT PRIMARY KEY,
    name TEXT NOT NULL,
    content_hash TEXT NOT NULL,
    file TEXT NOT NULL,
    source_format TEXT NOT NULL,
    bundled INTEGER NOT NULL DEFAULT 0,
    version INTEGER NOT NULL DEFAULT 1,
    active_bmap_id TEXT,
    created_s REAL NOT NULL,
    updated_s REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS artefacts (
    id TEXT PRIMARY KEY,
    map_id TEXT NOT NULL REFERENCES maps(id) ON DELETE CASCADE,
    kind TEXT NOT NULL,
    path TEXT NOT NULL,
    map_hash TEXT NOT NULL,
    model_id TEXT NOT NULL DEFAULT '',
    summary TEXT NOT NULL DEFAULT '{}',
    job_id TEXT,
    created_s REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS jobs (
    id TEXT PRIMARY KEY,
    map_id TEXT NOT NULL REFERENCES maps(id) ON DELETE CASCADE,
    kind TEXT NOT NULL,
    state TEXT NOT NULL,
    fraction REAL NOT NULL DEFAULT 0,
    stage TEXT NOT NULL DEFAULT '',
    params TEXT NOT NULL DEFAULT '{}',
    pid INTEGER,
    artefact_id TEXT,
    error TEXT,
    created_s REAL NOT NULL,
    updated_s REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS missions (
    id TEXT PRIMARY KEY,
    robot_id TEXT NOT NULL,
    map_id TEXT NOT NULL,
    bmap_id TEXT NOT NULL DEFAULT '',
    state TEXT NOT NULL,
    goal_x REAL NOT NULL,
    goal_y REAL NOT NULL,
    place TEXT,
    route TEXT NOT NULL DEFAULT '{}',
    created_s REAL NOT NULL,
    updated_s REAL NOT NULL
);
CREATE INDEX IF NOT EXISTS missions_robot ON missions(robot_id, created_s);
"""

JOB_STATES = ("queued", "running", "done", "failed", "cancelled")
FINAL_JOB_STATES = ("done", "failed", "cancelled")


class StoreError(Exception):
    """A registry operation cannot be done; ``status`` is the HTTP status it maps to."""

    def __init__(self, reason: str, status: int = 400) -> None:
        self.reason = reason
        self.status = status
        super().__init__(reason)


class NotFound(StoreError):
    def __init__(self, reason: str) -> None:
        super().__init__(reason, 404)


class Conflict(StoreError):
    def __init__(self, reason: str) -> None:
        super().__init__(reason, 409)


def check_id(value: str, what: str) -> str:
    if not isinstance(value, str) or not ID_RE.match(value):
        raise StoreError(f"invalid {what} {str(value)[:80]!r}: 1-64 letters, digits, '_' or '-'", 422)
    return value


def slug(name: str) -> str:
    s = re.sub(r"[^A-Za-z0-9_\-]+", "-", name).strip("-")[:64]
    return s or "map"


def new_id(prefix: str) -> str:
    return f"{prefix}-{time.strftime('%Y%m%d%H%M%S')}-{secrets.token_hex(3)}"


# ---------------------------------------------------------------------- atomic files
def atomic_write(path: Path, data: bytes, *, tmp_dir: Path | None = None) -> Path:
    """Write ``data`` to ``path`` so that ``path`` is either absent/old or complete
    (:func:`shared.common.files.atomic_write`: fsync of the file and its directory)."""
    return files.atomic_write(path, data, tmp_dir=tmp_dir)


# ---------------------------------------------------------------------- records
@dataclass(frozen=True)
class MapRecord:
    id: str
    name: str
    content_hash: str
    file: str
    source_format: str
    bundled: bool
    version: int
    active_bmap_id: str | None
    created_s: float
    updated_s: float


@dataclass(frozen=True)
class ArtefactRecord:
    id: str
    map_id: str
    kind: str
    path: str
    map_hash: str
    model_id: str
    summary: dict[str, Any]
    job_id: str | None
    created_s: float


@dataclass(frozen=True)
class JobRecord:
    id: str
    map_id: str
    kind: str
    state: str
    fraction: float
    stage: str
    params: dict[str, Any]
    pid: int | None
    artefact_id: str | None
    error: str | None
    created_s: float
    updated_s: float


@dataclass(frozen=True)
class MissionRecord:
    id: str
    robot_id: str
    map_id: str
    bmap_id: str
    state: str
    goal_x: float
    goal_y: float
    place: str | None
    route: dict[str, Any]
    created_s: float
    updated_s: float


def _map(r: sqlite3.Row) -> MapRecord:
    return MapRecord(
        r["id"], r["name"], r["content_hash"], r["file"], r["source_format"], bool(r["bundled"]), r["version"],
        r["active_bmap_id"], r["created_s"], r["updated_s"],
    )  # fmt: skip


def _artefact(r: sqlite3.Row) -> ArtefactRecord:
    return ArtefactRecord(
        r["id"], r["map_id"], r["kind"], r["path"], r["map_hash"], r["model_id"], json.loads(r["summary"]),
        r["job_id"], r["created_s"],
    )  # fmt: skip


def _job(r: sqlite3.Row) -> JobRecord:
    return JobRecord(
        r["id"], r["map_id"], r["kind"], r["state"], r["fraction"], r["stage"], json.loads(r["params"]), r["pid"],
        r["artefact_id"], r["error"], r["created_s"], r["updated_s"],
    )  # fmt: skip


def _mission(r: sqlite3.Row) -> MissionRecord:
    return MissionRecord(
        r["id"], r["robot_id"], r["map_id"], r["bmap_id"], r["state"], r["goal_x"], r["goal_y"], r["place"],
        json.loads(r["route"]), r["created_s"], r["updated_s"],
    )  # fmt: skip


# ---------------------------------------------------------------------- the store
class Store:
    """Registry + data directory. Thread-safe (one connection, one lock); several processes
    may open the same store (SQLite WAL; build jobs update their row from their own process)."""

    def __init__(self, data_dir: str | Path, *, recover: bool = True) -> None:
        self.root = Path(data_dir).resolve()
        for sub in ("maps", "bmaps", "cache", "tmp"):
            (self.root / sub).mkdir(parents=True, exist_ok=True)
        self.db_path = self.root / "registry.sqlite3"
        self._lock = threading.RLock()
        self.generation = 0  # +1 at every committed write of this process (the API's caches key on it)
        self._db = sqlite3.connect(str(self.db_path), timeout=30.0, check_same_thread=False, isolation_level=None)
        self._db.row_factory = sqlite3.Row
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=FULL")
        self._db.execute("PRAGMA foreign_keys=ON")
        self._db.execute("PRAGMA busy_timeout=30000")
        with self._lock:
            self._db.executescript(SCHEMA)
        self._map_cache: dict[str, FloorMap] = {}
        if recover:
            self.recover()

    @property
    def tmp_dir(self) -> Path:
        return self.root / "tmp"

    def close(self) -> None:
        with self._lock, contextlib.suppress(Exception):
            self._db.close()

    @contextlib.contextmanager
    def tx(self) -> Iterator[sqlite3.Connection]:
        """One immediate transaction (all or nothing)."""
        with self._lock:
            self._db.execute("BEGIN IMMEDIATE")
            try:
                yield self._db
            except BaseException:
                self._db.execute("ROLLBACK")
                raise
            self._db.execute("COMMIT")
            self.generation += 1

    def _q(self, sql: str, args: tuple[Any, ...] = ()) -> list[sqlite3.Row]:
        with self._lock:
            return list(self._db.execute(sql, args))

    # ------------------------------------------------------------------ meta
    def get_meta(self, key: str) -> str | None:
        rows = self._q("SELECT value FROM meta WHERE key=?", (key,))
        return rows[0]["value"] if rows else None

    def set_meta(self, key: str, value: str) -> None:
        with self.tx() as c:
            c.execute("INSERT INTO meta(key, value) VALUES(?, ?) ON CONFLICT(key) DO UPDATE SET value=excluded.value",
                      (key, value))

    # ------------------------------------------------------------------ maps
    def list_maps(self) -> list[MapRecord]:
        return [_map(r) for r in self._q("SELECT * FROM maps ORDER BY id")]

    def get_map(self, map_id: str) -> MapRecord:
        rows = self._q("SELECT * FROM maps WHERE id=?", (map_id,))
        if not rows:
            known = ", ".join(m.id for m in self.list_maps()) or "none"
            raise NotFound(f"no map {map_id!r} (known: {known})")
        return _map(rows[0])

    def has_map(self, map_id: str) -> bool:
        return bool(self._q("SELECT 1 FROM maps WHERE id=?", (map_id,)))

    def map_path(self, rec: MapRecord) -> Path:
        return self.root / rec.file

    def set_import_report(self, map_id: str, report: dict[str, Any] | None) -> None:
        """What the importer repaired when ``map_id`` was uploaded (the stored GeoJSON is already
        repaired, so it cannot tell); ``None`` forgets it."""
        self.set_meta(f"import_report:{map_id}", json.dumps(report))

    def get_import_report(self, map_id: str) -> dict[str, Any] | None:
        raw = self.get_meta(f"import_report:{map_id}")
        return json.loads(raw) if raw else None

    def load_map(self, map_id: str) -> FloorMap:
        """The stored map (cached by content hash)."""
        rec = self.get_map(map_id)
        cached = self._map_cache.get(rec.content_hash)
        if cached is not None and cached.name == rec.name:
            return cached
        from shared import maps as map_io

        fmap = map_io.read_geojson(self.map_path(rec).read_bytes())
        self._map_cache[rec.content_hash] = fmap
        return fmap

    def put_map(
        self, map_id: str, fmap: FloorMap, *, source_format: str, replace: bool = False, bundled: bool = False
    ) -> MapRecord:
        """Store a validated map under ``map_id`` (new, or a new version with ``replace``)."""
        from shared import maps as map_io

        check_id(map_id, "map id")
        h = fmap.content_hash()
        rel = f"maps/{map_id}/{h[:20]}.geojson"
        data = json.dumps(map_io.to_geojson(fmap), allow_nan=False, separators=(",", ":")).encode()
        atomic_write(self.root / rel, data, tmp_dir=self.tmp_dir)
        now = time.time()
        old_file: str | None = None
        with self.tx() as c:
            rows = list(c.execute("SELECT * FROM maps WHERE id=?", (map_id,)))
            if rows and not replace:
                raise Conflict(f"map {map_id!r} already exists; re-upload with PUT /maps/{map_id} to replace it")
            if rows:
                old = _map(rows[0])
                old_file = old.file
                c.execute(
                    "UPDATE maps SET name=?, content_hash=?, file=?, source_format=?, version=version+1, updated_s=? WHERE id=?",
                    (fmap.name, h, rel, source_format, now, map_id),
                )
            else:
                c.execute(
                    "INSERT INTO maps(id, name, content_hash, file, source_format, bundled, version, created_s, updated_s)"
                    " VALUES(?, ?, ?, ?, ?, ?, 1, ?, ?)",
                    (map_id, fmap.name, h, rel, source_format, int(bundled), now, now),
                )
        self._map_cache[h] = fmap
        if old_file and old_file != rel:
            with contextlib.suppress(OSError):
                (self.root / old_file).unlink()
        return self.get_map(map_id)

    def delete_map(self, map_id: str) -> None:
        rec = self.get_map(map_id)
        users = self.active_missions(map_id=map_id)
        if users:
            who = ", ".join(f"{m.robot_id} (mission {m.id})" for m in users)
            raise Conflict(f"map {map_id!r} is used by the current mission of {who}; cancel it first "
                           "(DELETE /robots/<id>/destination)")
        running = [j for j in self.list_jobs(map_id) if j.state not in FINAL_JOB_STATES]
        if running:
            raise Conflict(f"map {map_id!r} has a running build job {running[0].id}; cancel it first")
        arts = self.list_artefacts(map_id)
        with self.tx() as c:
            c.execute("DELETE FROM maps WHERE id=?", (map_id,))
        with contextlib.suppress(OSError):
            shutil.rmtree(self.root / "maps" / map_id)
        for a in arts:
            self._remove_artefact_files(a)
        del rec

    # ------------------------------------------------------------------ artefacts
    def artefact_dir(self, artefact_id: str) -> Path:
        return self.root / "bmaps" / check_id(artefact_id, "artefact id")

    def add_artefact(
        self,
        map_id: str,
        artefact_id: str,
        rel_path: str,
        *,
        kind: str = "bmap",
        map_hash: str,
        model_id: str = "",
        summary: dict[str, Any] | None = None,
        job_id: str | None = None,
        activate: bool = True,
    ) -> ArtefactRecord:
        """Register a finished artefact (its files must already be complete under the data dir);
        with ``activate`` it becomes the map's active one; the job (if any) is marked done — all in
        one transaction."""
        check_id(artefact_id, "artefact id")
        if not (self.root / rel_path).exists():
            raise StoreError(f"artefact file {rel_path} does not exist", 500)
        now = time.time()
        with self.tx() as c:
            if not list(c.execute("SELECT 1 FROM maps WHERE id=?", (map_id,))):
                raise NotFound(f"no map {map_id!r}")
            c.execute(
                "INSERT INTO artefacts(id, map_id, kind, path, map_hash, model_id, summary, job_id, created_s)"
                " VALUES(?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (artefact_id, map_id, kind, rel_path, map_hash, model_id, json.dumps(summary or {}), job_id, now),
            )
            if activate:
                c.execute("UPDATE maps SET active_bmap_id=?, updated_s=? WHERE id=?", (artefact_id, now, map_id))
            if job_id:
                c.execute(
                    "UPDATE jobs SET state='done', fraction=1.0, stage='done', artefact_id=?, updated_s=? WHERE id=?",
                    (artefact_id, now, job_id),
                )
        return self.get_artefact(artefact_id)

    def get_artefact(self, artefact_id: str, map_id: str | None = None) -> ArtefactRecord:
        rows = self._q("SELECT * FROM artefacts WHERE id=?", (artefact_id,))
        if not rows or (map_id is not None and rows[0]["map_id"] != map_id):
            where = f" of map {map_id!r}" if map_id else ""
            raise NotFound(f"no behavioural map {artefact_id!r}{where}")
        return _artefact(rows[0])

    def list_artefacts(self, map_id: str) -> list[ArtefactRecord]:
        return [_artefact(r) for r in self._q("SELECT * FROM artefacts WHERE map_id=? ORDER BY created_s", (map_id,))]

    def set_active(self, map_id: str, artefact_id: str | None) -> None:
        if artefact_id is not None:
            self.get_artefact(artefact_id, map_id)
        with self.tx() as c:
            c.execute("UPDATE maps SET active_bmap_id=?, updated_s=? WHERE id=?", (artefact_id, time.time(), map_id))

    def _remove_artefact_files(self, a: ArtefactRecord) -> None:
        p = self.root / a.path
        target = p.parent if p.parent.parent == self.root / "bmaps" else p
        with contextlib.suppress(OSError):
            if target.is_dir():
                shutil.rmtree(target)
            else:
                target.unlink()

    # ------------------------------------------------------------------ jobs
    def create_job(self, map_id: str, kind: str, params: dict[str, Any]) -> JobRecord:
        self.get_map(map_id)
        jid = new_id("job")
        now = time.time()
        with self.tx() as c:
            c.execute(
                "INSERT INTO jobs(id, map_id, kind, state, fraction, stage, params, created_s, updated_s)"
                " VALUES(?, ?, ?, 'queued', 0, 'queued', ?, ?, ?)",
                (jid, map_id, kind, json.dumps(params), now, now),
            )
        return self.get_job(jid)

    def get_job(self, job_id: str, map_id: str | None = None) -> JobRecord:
        rows = self._q("SELECT * FROM jobs WHERE id=?", (job_id,))
        if not rows or (map_id is not None and rows[0]["map_id"] != map_id):
            raise NotFound(f"no build job {job_id!r}" + (f" for map {map_id!r}" if map_id else ""))
        return _job(rows[0])

    def list_jobs(self, map_id: str | None = None) -> list[JobRecord]:
        if map_id is None:
            return [_job(r) for r in self._q("SELECT * FROM jobs ORDER BY created_s")]
        return [_job(r) for r in self._q("SELECT * FROM jobs WHERE map_id=? ORDER BY created_s", (map_id,))]

    def update_job(self, job_id: str, *, only_if_active: bool = True, **fields: Any) -> bool:
        """Update a job's columns; with ``only_if_active`` a finished job is left alone. True if updated."""
        allowed = {"state", "fraction", "stage", "pid", "artefact_id", "error"}
        bad = set(fields) - allowed
        if bad:
            raise ValueError(f"unknown job fields {sorted(bad)}")
        if "state" in fields and fields["state"] not in JOB_STATES:
            raise ValueError(f"unknown job state {fields['state']!r}")
        cols = ", ".join(f"{k}=?" for k in fields)
        sql = f"UPDATE jobs SET {cols}, updated_s=? WHERE id=?"
        if only_if_active:
            sql += " AND state NOT IN ('done', 'failed', 'cancelled')"
        with self.tx() as c:
            cur = c.execute(sql, (*fields.values(), time.time(), job_id))
            return cur.rowcount > 0

    # ------------------------------------------------------------------ missions
    def add_mission(
        self, mission_id: str, robot_id: str, map_id: str, bmap_id: str, goal: tuple[float, float],
        place: str | None, route: dict[str, Any],
    ) -> MissionRecord:  # fmt: skip
        """Record a new mission; the robot's previous active mission becomes 'superseded'."""
        now = time.time()
        with self.tx() as c:
            c.execute(
                "UPDATE missions SET state='superseded', updated_s=? WHERE robot_id=? AND state='active'", (now, robot_id)
            )
            c.execute(
                "INSERT INTO missions(id, robot_id, map_id, bmap_id, state, goal_x, goal_y, place, route, created_s, updated_s)"
                " VALUES(?, ?, ?, ?, 'active', ?, ?, ?, ?, ?, ?)",
                (mission_id, robot_id, map_id, bmap_id, goal[0], goal[1], place, json.dumps(route), now, now),
            )
        return MissionRecord(mission_id, robot_id, map_id, bmap_id, "active", float(goal[0]), float(goal[1]), place,
                             route, now, now)  # fmt: skip

    def get_mission(self, mission_id: str) -> MissionRecord:
        rows = self._q("SELECT * FROM missions WHERE id=?", (mission_id,))
        if not rows:
            raise NotFound(f"no mission {mission_id!r}")
        return _mission(rows[0])

    def current_mission(self, robot_id: str) -> MissionRecord | None:
        rows = self._q("SELECT * FROM missions WHERE robot_id=? AND state='active' ORDER BY created_s DESC LIMIT 1", (robot_id,))
        return _mission(rows[0]) if rows else None

    def last_mission(self, robot_id: str) -> MissionRecord | None:
        rows = self._q("SELECT * FROM missions WHERE robot_id=? ORDER BY created_s DESC LIMIT 1", (robot_id,))
        return _mission(rows[0]) if rows else None

    def mission_brief(self, robot_id: str) -> tuple[MissionRecord | None, str | None]:
        """(the robot's active mission without its route (``route`` = {}), the map of its last mission): what
        the status needs, without decoding the stored routes."""
        cols = "id, robot_id, map_id, bmap_id, state, goal_x, goal_y, place, created_s, updated_s"
        with self._lock:
            cur = self._q(f"SELECT {cols} FROM missions WHERE robot_id=? AND state='active' ORDER BY created_s DESC LIMIT 1",
                          (robot_id,))  # fmt: skip
            last = self._q("SELECT map_id FROM missions WHERE robot_id=? ORDER BY created_s DESC LIMIT 1", (robot_id,))
        rec = None
        if cur:
            r = cur[0]
            rec = MissionRecord(r["id"], r["robot_id"], r["map_id"], r["bmap_id"], r["state"], r["goal_x"], r["goal_y"],
                                r["place"], {}, r["created_s"], r["updated_s"])  # fmt: skip
        return rec, (last[0]["map_id"] if last else None)

    def active_missions(self, map_id: str | None = None) -> list[MissionRecord]:
        if map_id is None:
            return [_mission(r) for r in self._q("SELECT * FROM missions WHERE state='active'")]
        return [_mission(r) for r in self._q("SELECT * FROM missions WHERE state='active' AND map_id=?", (map_id,))]

    def end_mission(self, mission_id: str, state: str = "cancelled") -> None:
        with self.tx() as c:
            c.execute("UPDATE missions SET state=?, updated_s=? WHERE id=? AND state='active'", (state, time.time(), mission_id))

    def robots_with_missions(self) -> list[str]:
        return [r["robot_id"] for r in self._q("SELECT DISTINCT robot_id FROM missions ORDER BY robot_id")]

    # ------------------------------------------------------------------ integrity
    def recover(self) -> dict[str, int]:
        """Start-up clean-up: delete temporary and unreferenced files; jobs whose process is
        gone are marked failed. Returns counts of what was done."""
        import psutil

        done = {"tmp_files": 0, "orphan_files": 0, "stale_jobs": 0}
        for p in self.tmp_dir.iterdir():
            with contextlib.suppress(OSError):
                shutil.rmtree(p) if p.is_dir() else p.unlink()
                done["tmp_files"] += 1
        referenced = {m.file for m in self.list_maps()}
        for p in (self.root / "maps").rglob("*"):
            if p.is_file() and str(p.relative_to(self.root)) not in referenced:
                with contextlib.suppress(OSError):
                    p.unlink()
                    done["orphan_files"] += 1
        for d in (self.root / "maps").iterdir():
            if d.is_dir() and not any(d.iterdir()):
                with contextlib.suppress(OSError):
                    d.rmdir()
        art_dirs = {Path(r["path"]).parts[1] for r in self._q("SELECT path FROM artefacts") if len(Path(r["path"]).parts) > 1}
        live_jobs = {j.id for j in self.list_jobs() if j.state not in FINAL_JOB_STATES}
        for d in (self.root / "bmaps").iterdir():
            if d.name not in art_dirs and d.name not in live_jobs:
                with contextlib.suppress(OSError):
                    shutil.rmtree(d) if d.is_dir() else d.unlink()
                    done["orphan_files"] += 1
        for j in self.list_jobs():
            if j.state in FINAL_JOB_STATES:
                continue
            alive = j.pid is not None and psutil.pid_exists(j.pid)
            if alive:
                with contextlib.suppress(psutil.Error):
                    alive = psutil.Process(j.pid).status() != psutil.STATUS_ZOMBIE
            if not alive:
                self.update_job(j.id, state="failed", error="interrupted: the API or the build process stopped")
                done["stale_jobs"] += 1
        return done

    def check(self) -> list[str]:
        """Invariant violations (empty list = consistent)."""
        from shared import maps as map_io

        problems: list[str] = []
        with self._lock:
            ok = self._db.execute("PRAGMA integrity_check").fetchone()[0]
        if ok != "ok":
            problems.append(f"sqlite integrity_check: {ok}")
        for m in self.list_maps():
            p = self.root / m.file
            if not p.is_file():
                problems.append(f"map {m.id}: file {m.file} missing")
                continue
            try:
                fmap = map_io.read_geojson(p.read_bytes())
            except MapError as exc:
                problems.append(f"map {m.id}: file {m.file} does not parse: {exc}")
                continue
            if fmap.content_hash() != m.content_hash:
                problems.append(f"map {m.id}: content hash differs from the registry")
            if m.active_bmap_id is not None:
                rows = self._q("SELECT * FROM artefacts WHERE id=?", (m.active_bmap_id,))
                if not rows:
                    problems.append(f"map {m.id}: active behavioural map {m.active_bmap_id} not registered")
        for r in self._q("SELECT * FROM artefacts"):
            if not (self.root / r["path"]).exists():
                problems.append(f"artefact {r['id']}: file {r['path']} missing")
        return problems
