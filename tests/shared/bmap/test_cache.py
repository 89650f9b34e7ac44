"""A behavioural map for any floor map: the shipped one, else built once and cached."""

from __future__ import annotations

from shared.bmap.cache import bmap_for, bmap_with_path, cache_key
from shared.maps.model import FloorMap, validate_map
from tests.factories import FakeModel, sq


def room() -> FloorMap:
    return validate_map(FloorMap(name="room", boundary=sq(0, 0, 8, 6), obstacles=(sq(3.5, 2.5, 4.5, 3.5),),
                                 boundary_explicit=True))  # fmt: skip


def test_built_once_then_taken_from_the_cache(tmp_path) -> None:
    fmap, model = room(), FakeModel()
    said: list[str] = []
    b1, p1, o1 = bmap_with_path(fmap, model, cache_dir=tmp_path, say=said.append)
    assert o1 == "built" and p1.is_file() and said and "room" in said[0]
    b2, o2 = bmap_for(fmap, model, cache_dir=tmp_path)
    assert o2 == "cache" and b2.bmap_id == b1.bmap_id
    assert cache_key(fmap, FakeModel("other")) != cache_key(fmap, model)  # another model: another file


def test_the_shipped_map_is_used_for_a_bundled_map() -> None:
    from shared.behaviour.classifier import load_model
    from shared.maps.loading import load_map

    _b, path, origin = bmap_with_path(load_map("cross"), load_model("default"))
    assert origin == "shipped" and path.name == "cross.npz"
