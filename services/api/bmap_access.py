"""The API's view of behavioural maps (shared.bmap: artefact, build): load with a cache, summarise,
export cells for the web page, plot. Also the bundled-artefact registration at first start.

A behavioural map is tied to its map's content hash. Editing only the named places or danger
zones of a map (PATCH) does not change its walls, so an artefact stays usable when its map's
*geometry key* (sha256 of boundary + obstacles) is unchanged; :func:`geometry_key` is that key.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import threading
from pathlib import Path
from typing import Any

import numpy as np

from shared.behaviour.windows import CLASSES
from shared.maps.model import FloorMap


def geometry_key(fmap: FloorMap) -> str:
    c = fmap.canonical()
    blob = json.dumps({k: c[k] for k in ("boundary", "boundary_explicit", "obstacles")}, sort_keys=True).encode()
    return hashlib.sha256(blob).hexdigest()


def summarise(bmap: Any) -> dict[str, Any]:
    s = dict(bmap.summary())
    meta = getattr(bmap, "meta", {}) or {}
    for k in ("build_s", "model_name", "seed", "created"):
        if k in meta:
            s[k] = meta[k]
    s.pop("grid", None)
    g = bmap.grid
    s["grid"] = {"origin": [float(g.origin_x), float(g.origin_y)], "cell_m": float(g.cell_m), "nx": int(g.nx), "ny": int(g.ny)}
    cov = dict(s.get("coverage", {}))
    cov.pop("uncovered", None)
    cov.pop("rounds", None)
    s["coverage"] = cov
    return s


def cells(bmap: Any) -> dict[str, Any]:
    """Grid geometry and, per cell (row-major, iy * nx + ix), the dominant class index (−1 = none)
    and its share of the cell's windows: what the web page colours."""
    g = bmap.grid
    dom = bmap.dominant_class()
    tot = bmap.class_counts.sum(axis=1)
    share = np.where(tot > 0, bmap.class_counts.max(axis=1) / np.maximum(tot, 1), 0.0)
    dom = np.where(g.valid, dom, -1)
    return {
        "origin": [float(g.origin_x), float(g.origin_y)],
        "cell_m": float(g.cell_m),
        "nx": int(g.nx),
        "ny": int(g.ny),
        "classes": list(CLASSES),
        "dominant": [int(v) for v in dom],
        "share": [round(float(v), 3) for v in share],
    }


class BmapCache:
    """Loaded behavioural maps by artefact path (loading parses an npz: cache it)."""

    def __init__(self) -> None:
        self._cache: dict[str, Any] = {}
        self._lock = threading.Lock()

    def load(self, path: Path) -> Any:
        """Load (once) the artefact at ``path``; compatibility with a map is the caller's check
        (artefact map hash == map content hash, or same :func:`geometry_key`)."""
        from shared.bmap.artefact import BehaviouralMap

        key = str(path)
        with self._lock:
            bm = self._cache.get(key)
        if bm is None:
            bm = BehaviouralMap.load(path)
            with self._lock:
                self._cache[key] = bm
        return bm

    def has(self, path: Path) -> bool:
        """Whether the artefact at ``path`` is loaded already."""
        with self._lock:
            return str(path) in self._cache

    def forget(self, path: Path) -> None:
        with self._lock:
            self._cache.pop(str(path), None)


def shipped_bmap(map_name: str) -> Path | None:
    from shared.bmap.artefact import default_bmap_path

    p = default_bmap_path(map_name)
    return p if p.is_file() else None


def register_bundled(store: Any, *, log: Any = None) -> list[str]:
    """Register the bundled maps once (store meta ``bundled:<name>``) and, once it exists, their
    shipped behavioural map as the active one (meta ``bundled-bmap:<name>``). Returns what was done."""
    from shared import maps as map_io
    from shared.maps.loading import BUNDLED

    done: list[str] = []
    for name in BUNDLED:
        if store.get_meta(f"bundled:{name}") is None:
            if not store.has_map(name):
                fmap = map_io.load_bundled(name)
                store.put_map(name, fmap, source_format="bundled", bundled=True)
                store.set_import_report(name, fmap.import_report.as_dict() if fmap.import_report else None)
                done.append(f"map {name}")
            store.set_meta(f"bundled:{name}", "1")
        if store.get_meta(f"bundled-bmap:{name}") is not None or not store.has_map(name):
            continue
        src = shipped_bmap(name)
        if src is None:
            continue
        rec = store.get_map(name)
        from shared.bmap.artefact import BehaviouralMap, BehaviouralMapError

        try:
            bm = BehaviouralMap.load(src, fmap=store.load_map(name))
        except BehaviouralMapError as exc:
            if log is not None:
                log.warning("shipped behavioural map of %s not registered: %s", name, exc)
            store.set_meta(f"bundled-bmap:{name}", "skipped")
            continue
        aid = f"bmap-{name}-shipped"
        tmp = store.tmp_dir / aid
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        shutil.copyfile(src, tmp / src.name)
        from shared.common.files import publish_dir

        final = store.artefact_dir(aid)
        shutil.rmtree(final, ignore_errors=True)
        publish_dir(tmp, final)  # the copy fsynced, renamed whole, the parent fsynced
        summary = summarise(bm)
        summary["shipped"] = True
        summary["geometry_key"] = geometry_key(store.load_map(name))
        store.add_artefact(
            name, aid, f"bmaps/{aid}/{src.name}", map_hash=bm.map_hash, model_id=bm.model_id, summary=summary,
            activate=rec.active_bmap_id is None,
        )  # fmt: skip
        store.set_meta(f"bundled-bmap:{name}", aid)
        done.append(f"bmap {name}")
    return done
