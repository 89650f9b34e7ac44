"""Path sets by protocol name, and the on-disk cache of cross-protocol sets."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from shared.maps.model import FloorMap
from shared.planning import path_sets
from shared.planning.path_sets import cross_paths, generate_paths, generator_fingerprint, resolve_protocol
from shared.planning.paths import PathError
from tests.factories import sq


def cross_map() -> FloorMap:
    return FloorMap(name="cross", boundary=sq(0, 0, 20, 20),
                    obstacles=(sq(0, 0, 8, 8), sq(12, 0, 20, 8), sq(12, 12, 20, 20), sq(0, 12, 8, 20)))


ROOM = FloorMap(name="room", boundary=sq(0, 0, 10, 6), obstacles=(sq(4, 2, 6, 4),))


def test_resolve_protocol() -> None:
    assert resolve_protocol(cross_map(), "auto") == "cross"
    assert resolve_protocol(ROOM, "auto") == "random"
    assert resolve_protocol(ROOM, "cross") == "cross" and resolve_protocol(cross_map(), "random") == "random"


def test_generate_paths_by_protocol() -> None:
    cross = generate_paths(cross_map(), "cross", 6, seed=1, rotations=(0, 90), workers=1)
    assert np.bincount(cross.labels).tolist() == [2, 2, 2] and cross.meta["rotations"] == [0, 90]
    rnd = generate_paths(ROOM, "random", 3, seed=1, workers=1)
    assert len(rnd) == 3 and (rnd.labels == -1).all()
    with pytest.raises(PathError):
        generate_paths(ROOM, "cross", 3, seed=1, workers=1)


def test_cross_paths_are_cached_per_map_count_seed(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    fmap = cross_map()
    first = cross_paths(fmap, 3, 7, workers=1, cache_dir=tmp_path)
    files = list(tmp_path.glob("paths-*.npz"))
    assert len(files) == 1

    def no_generation(*a: object, **k: object) -> None:
        raise AssertionError("regenerated although cached")

    monkeypatch.setattr(path_sets, "generate_cross_paths", no_generation)
    again = cross_paths(fmap, 3, 7, workers=1, cache_dir=tmp_path)
    assert all(np.array_equal(p.x, q.x) for p, q in zip(first.paths, again.paths, strict=True))
    with pytest.raises(AssertionError, match="regenerated"):  # another seed is another set
        cross_paths(fmap, 3, 8, workers=1, cache_dir=tmp_path)
    monkeypatch.undo()
    files[0].write_bytes(b"not an npz")  # an unreadable cache file is regenerated and rewritten
    assert len(cross_paths(fmap, 3, 7, workers=1, cache_dir=tmp_path)) == 3
    assert files[0].stat().st_size > 100
    other = tmp_path / "none"
    cross_paths(fmap, 3, 7, workers=1, use_cache=False, cache_dir=other)
    assert not other.exists()


def test_cross_paths_error_names_the_map(tmp_path: Path) -> None:
    with pytest.raises(PathError, match="cannot generate cross paths on map 'room'"):
        cross_paths(ROOM, 3, 0, workers=1, cache_dir=tmp_path)


def test_fingerprint_follows_the_generator_settings(monkeypatch: pytest.MonkeyPatch) -> None:
    from shared import settings

    before = generator_fingerprint()
    assert before == generator_fingerprint() and len(before) == 16
    monkeypatch.setenv("HUMANAV_PRM__CLEARANCE_M", "0.25")
    settings.get_settings.cache_clear()
    try:
        assert generator_fingerprint() != before
    finally:
        monkeypatch.delenv("HUMANAV_PRM__CLEARANCE_M")
        settings.get_settings.cache_clear()
    assert generator_fingerprint() == before
