"""A behavioural map for any floor map, built once and cached: the one a tool uses when given none.

:func:`bmap_for` returns the shipped map of a bundled floor map when it matches the model, else
``data/cache/bmaps/<map hash>-<model id>.npz`` — built with :func:`shared.bmap.build.build_behavioural_map`
on the first call (seconds on a room, a minute or two on a whole building floor) and reused while
the map content, the model and the bmap settings stay the same (the key covers all three).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from shared.bmap.artefact import BehaviouralMap, BehaviouralMapError, default_bmap_path, model_identity
from shared.maps.model import FloorMap


def default_cache_dir() -> Path:
    from shared.settings import REPO_ROOT

    return REPO_ROOT / "data" / "cache" / "bmaps"


def cache_key(fmap: FloorMap, model: Any) -> str:
    from shared.settings import get_settings

    s = get_settings()
    blob = json.dumps({"map": fmap.content_hash(), "model": model_identity(model), "bmap": s.bmap.model_dump(),
                       "prm": s.prm.model_dump(), "paths": s.paths.model_dump()}, sort_keys=True)  # fmt: skip
    return f"{fmap.content_hash()[:12]}-{hashlib.sha256(blob.encode()).hexdigest()[:12]}"


def bmap_for(fmap: FloorMap, model: Any, *, cache_dir: str | Path | None = None,
             say: Callable[[str], None] | None = None) -> tuple[BehaviouralMap, str]:  # fmt: skip
    """The behavioural map for ``fmap`` and ``model`` and where it came from (``shipped``, ``cache`` or ``built``)."""
    bmap, _path, origin = bmap_with_path(fmap, model, cache_dir=cache_dir, say=say)
    return bmap, origin


def bmap_with_path(fmap: FloorMap, model: Any, *, cache_dir: str | Path | None = None,
                   say: Callable[[str], None] | None = None) -> tuple[BehaviouralMap, Path, str]:  # fmt: skip
    """:func:`bmap_for` and the file it is in (for processes that load it themselves)."""
    from shared.bmap.build import build_behavioural_map

    mid = model_identity(model)
    shipped = default_bmap_path(fmap.name)
    if shipped.is_file():
        try:
            return BehaviouralMap.load(shipped, fmap=fmap, model_id=mid), shipped, "shipped"
        except BehaviouralMapError:
            pass  # another map of the same name, or another model: build one
    d = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    path = d / f"{cache_key(fmap, model)}.npz"
    if path.is_file():
        try:
            return BehaviouralMap.load(path, fmap=fmap, model_id=mid), path, "cache"
        except BehaviouralMapError:
            pass  # unreadable or stale: rebuild
    if say is not None:
        say(f"building a behavioural map for {fmap.name} (cached as {path})")
    bmap = build_behavioural_map(fmap, model, map_source=fmap.name)
    d.mkdir(parents=True, exist_ok=True)
    bmap.save(path)
    return bmap, path, "built"
