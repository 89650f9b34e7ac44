"""Path sets by protocol name, and cross-protocol sets cached on disk (``data/cache/classifier/``).

:func:`resolve_protocol` turns ``auto`` into ``cross`` (the map has a cross layout) or
``random``; :func:`generate_paths` generates a set by protocol name (``humanav paths``,
``humanav bench paths``).

Generating the paper's 1800 cross paths takes a while, and training/evaluating the
classifier asks for the same set again and again. :func:`cross_paths` keys a set by the map's
content hash, the count, the seed and :func:`generator_fingerprint` (the path generator's
sources and its settings), so a cached set goes stale by itself when any of them changes.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from shared.maps.model import FloorMap
from shared.planning.paths import PathError, cross_layout, generate_cross_paths, generate_random_paths
from shared.planning.sampling import PathSet, PathSetError

#: sources of the path generator (relative to the repository root), hashed into the cache key.
GENERATOR_SOURCES = ("shared/planning/paths.py", "shared/planning/plan.py", "shared/planning/prm.py",
                     "shared/planning/fitting.py", "shared/planning/clothoid_spline.py")


PROTOCOLS = ("auto", "random", "cross")


def resolve_protocol(fmap: FloorMap, protocol: str) -> str:
    """``auto`` → ``cross`` when the map has a cross layout, else ``random``; other names unchanged."""
    if protocol != "auto":
        return protocol
    try:
        cross_layout(fmap)
    except PathError:
        return "random"
    return "cross"


def generate_paths(fmap: FloorMap, protocol: str, count: int, seed: int, rotations: tuple[int, ...] = (0,),
                   workers: int | None = None, progress: bool = False) -> PathSet:
    """``count`` paths of a resolved protocol: ``cross`` (rotated by ``rotations``) or ``random``.
    Raises PathError / PRMError (no cross layout, no roadmap, nothing plannable)."""
    if protocol == "cross":
        return generate_cross_paths(fmap, count, seed, rotations=rotations, workers=workers, progress=progress)
    return generate_random_paths(fmap, count, seed, workers=workers, progress=progress)


def default_cache_dir() -> Path:
    """``<repo>/data/cache/classifier`` (git-ignored)."""
    from shared.settings import REPO_ROOT

    return REPO_ROOT / "data" / "cache" / "classifier"


def generator_fingerprint() -> str:
    """Hash of the path-generator sources and settings, so cached path sets go stale when they change."""
    from shared.settings import REPO_ROOT, get_settings

    h = hashlib.sha256()
    for rel in GENERATOR_SOURCES:
        p = REPO_ROOT / rel
        if p.is_file():
            h.update(p.read_bytes())
    s = get_settings()
    h.update(json.dumps({"paths": s.paths.model_dump(), "prm": s.prm.model_dump()}, sort_keys=True).encode())
    return h.hexdigest()[:16]


def cache_key(fmap: FloorMap, count: int, seed: int) -> str:
    return hashlib.sha256(f"{fmap.content_hash()}|{count}|{seed}|{generator_fingerprint()}".encode()).hexdigest()[:20]


def cross_paths(fmap: FloorMap, count: int, seed: int, workers: int | None = None, progress: bool = False,
                use_cache: bool = True, cache_dir: Path | None = None) -> PathSet:
    """Cross-protocol paths, cached under ``cache_dir`` (default :func:`default_cache_dir`).

    A cached file that cannot be read is regenerated (and rewritten). Raises :class:`PathError`
    naming the map when the map has no cross layout or the paths cannot be generated."""
    path = (cache_dir or default_cache_dir()) / f"paths-{cache_key(fmap, count, seed)}.npz"
    if use_cache and path.is_file():
        try:
            return PathSet.load(path)
        except PathSetError:
            pass
    try:
        ps = generate_cross_paths(fmap, count, seed, workers=workers, progress=progress)
    except ValueError as exc:
        raise PathError(f"cannot generate cross paths on map {fmap.name!r}: {exc}") from exc
    if use_cache:
        ps.save(path)
    return ps
