"""FloorMap model and its validation helpers (shared/maps/model.py)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from shared.maps.model import DangerZone, FloorMap, MapError, Marker, Place, ring_polygon, validate_map, validate_ring
from tests.factories import REPO

SQUARE = ((0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (0.0, 10.0), (0.0, 0.0))
PILLAR = ((4.0, 4.0), (6.0, 4.0), (6.0, 6.0), (4.0, 6.0), (4.0, 4.0))
# outer 0..20 wall ring with a zero-width slit into the inner 1..19 hole (as square.txt)
KEYHOLE = (
    (0, 0), (0, 20), (20, 20), (20, 0), (1, 0), (1, 1), (19, 1), (19, 19), (1, 19), (1, 1), (1, 0), (0, 0),
)  # fmt: skip


def room(**kw: object) -> FloorMap:
    return FloorMap(name="room", boundary=SQUARE, obstacles=(PILLAR,), boundary_explicit=True, **kw)  # type: ignore[arg-type]


def test_free_space_and_contains_vectorised() -> None:
    m = room()
    assert m.free_area == pytest.approx(100 - 4)
    got = m.contains(np.array([1.0, 5.0, 11.0]), np.array([1.0, 5.0, 5.0]))
    assert got.tolist() == [True, False, False]
    assert m.bounds == (0.0, 0.0, 10.0, 10.0)


def test_inflated_free_space_shrinks() -> None:
    m = room()
    inflated = m.inflated_free_space(0.5)
    # outer walls move in by 0.5 (9 x 9) and the pillar grows to 3 x 3 (mitre joins)
    assert inflated.area == pytest.approx(81 - 9)
    assert m.inflated_free_space(0.0) is m.free_space


def test_content_hash_ignores_name_and_tracks_content() -> None:
    a = room()
    b = dataclasses.replace(room(), name="other")
    assert a.content_hash() == b.content_hash()
    assert a != b  # the name is part of equality, not of the content
    c = dataclasses.replace(a, places=(Place("door", 1.0, 1.0),))
    assert c.content_hash() != a.content_hash()
    assert hash(a) == hash(room())


def test_place_marker_and_danger_lookup() -> None:
    m = room(
        places=(Place("door", 1.0, 1.0),),
        markers=(Marker(7, 2.0, 2.0, 0.5),),
        danger_zones=(DangerZone("stairs", ((7.0, 7.0), (9.0, 7.0), (9.0, 9.0), (7.0, 9.0), (7.0, 7.0))),),
    )
    assert m.place("door").x == 1.0
    with pytest.raises(MapError, match="unknown place 'nowhere'.*known: door"):
        m.place("nowhere")
    assert m.marker(7) == Marker(7, 2.0, 2.0, 0.5)
    assert m.marker(8) is None
    assert m.in_danger_zone(8.0, 8.0) and not m.in_danger_zone(1.0, 1.0)
    assert m.validate() is m


def test_keyhole_ring_is_accepted_and_encloses_the_wall_only() -> None:
    ring = validate_ring(KEYHOLE)
    assert ring_polygon(ring).area == pytest.approx(400 - 324)
    m = FloorMap(name="k", boundary=((0, 0), (20, 0), (20, 20), (0, 20), (0, 0)), obstacles=(ring,))
    assert m.free_area == pytest.approx(324)


@pytest.mark.parametrize(
    ("ring", "reason"),
    [
        (((0, 0), (1, 0), (0, 0)), "at least 4 vertices"),
        (((0, 0), (1, 0), (1, 1), (0, 1)), "not closed"),
        (((0, 0), (2, 2), (2, 0), (0, 2), (0, 0)), "self-intersecting"),
        (((0, 0), (1, 0), (2, 0), (0, 0)), "zero area"),
        (((0, 0), (1, 0), (0, 0), (1, 0), (0, 0)), "fewer than 3 distinct"),
        (((0, 0), (float("nan"), 0), (1, 1), (0, 0)), "finite"),
        (((0, 0), (float("inf"), 0), (1, 1), (0, 0)), "finite"),
        ((("a", 0), (1, 0), (1, 1), ("a", 0)), "not numeric"),
        # a ring wound twice round the same square: its repaired area is half its signed area
        (tuple(SQUARE[:-1]) * 2 + (SQUARE[0],), "self-intersecting"),
    ],
)
def test_validate_ring_rejects(ring: tuple, reason: str) -> None:
    with pytest.raises(MapError, match=reason) as info:
        validate_ring(ring, what="test ring", file="f.txt", line=3)
    assert info.value.file == "f.txt" and info.value.line == 3
    assert str(info.value).startswith("f.txt:3: test ring")


def test_boundary_must_be_simple() -> None:
    m = FloorMap(name="k", boundary=tuple((float(x), float(y)) for x, y in KEYHOLE))
    with pytest.raises(MapError, match="boundary.*self-intersecting"):
        m.validate()


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        ({"places": (Place("a", 1, 1), Place("a", 2, 2))}, "duplicate place name 'a'"),
        ({"places": (Place("in_pillar", 5, 5),)}, "not in the free space"),
        ({"places": (Place("", 1, 1),)}, "non-empty name"),
        ({"markers": (Marker(1, 1, 1, 0), Marker(1, 2, 2, 0))}, "duplicate marker id 1"),
        ({"markers": (Marker(1, 50, 1, 0),)}, "outside the map boundary"),
        ({"markers": (Marker(1, 1, 1, float("nan")),)}, "finite"),
        ({"obstacles": (SQUARE,)}, "no free space"),
        ({"boundary": ((0, 0), (5000, 0), (5000, 1), (0, 1), (0, 0))}, "max_extent_m"),
        ({"danger_zones": (DangerZone("", PILLAR),)}, "non-empty name"),
    ],
)
def test_validate_map_rejects(change: dict, reason: str) -> None:
    with pytest.raises(MapError, match=reason):
        validate_map(dataclasses.replace(room(), **change))


def test_max_vertices_from_settings(monkeypatch: pytest.MonkeyPatch) -> None:
    from shared import settings

    monkeypatch.setenv("HUMANAV_MAPS__MAX_VERTICES", "8")
    settings.get_settings.cache_clear()
    try:
        with pytest.raises(MapError, match="max_vertices = 8"):
            room().validate()
    finally:
        monkeypatch.delenv("HUMANAV_MAPS__MAX_VERTICES")
        settings.get_settings.cache_clear()


def test_map_error_message_names_file_and_line() -> None:
    assert str(MapError("bad", file="a.txt", line=4)) == "a.txt:4: bad"
    assert str(MapError("bad", line=4)) == "line 4: bad"
    assert str(MapError("bad")) == "bad"
    e = MapError("bad", file="a.txt")
    assert (e.reason, e.file, e.line) == ("bad", "a.txt", None)
    assert isinstance(e, ValueError)


def test_union_disjoint_groups_matches_unary_union() -> None:
    from shapely.geometry import box
    from shapely.ops import unary_union

    from shared.maps.model import union_disjoint_groups

    rng = np.random.default_rng(3)
    xy = rng.uniform(0, 30, size=(300, 2))
    polys = [box(x, y, x + 1.0, y + 1.0) for x, y in xy]  # many overlap, many stand alone
    fast, ref = union_disjoint_groups(polys), unary_union(polys)
    assert fast.is_valid
    assert fast.area == pytest.approx(ref.area)
    assert fast.symmetric_difference(ref).area == pytest.approx(0.0, abs=1e-9)


def test_model_imports_no_format_module_and_the_block_has_no_cycle() -> None:
    from tests.factories import module_imports, package_import_cycle

    assert {m for m in module_imports("shared.maps.model") if m.startswith("shared.maps")} == set()
    assert package_import_cycle("shared.maps") is None
    # submodules import each other by full module path, never through the package
    for p in sorted((REPO / "shared" / "maps").glob("*.py")):
        if p.stem != "__init__":
            assert "shared.maps" not in module_imports(f"shared.maps.{p.stem}"), p.name


def test_the_import_report_is_not_content() -> None:
    from shared.maps.model import ImportReport

    rep = ImportReport("polygon-text", rings=2, rings_closed=1, max_closure_gap_m=1e-6, tolerance_m=0.001)
    m = dataclasses.replace(room(), import_report=rep)
    assert m == room() and hash(m) == hash(room()) and m.content_hash() == room().content_hash()
    assert dataclasses.replace(m, name="other").import_report is rep
    more = rep.merged(ImportReport("sidecar", rings=1, duplicate_vertices=2, tolerance_m=0.001, notes=("z",)))
    assert (more.source_format, more.rings, more.rings_closed, more.duplicate_vertices, more.notes) == (
        "polygon-text", 3, 1, 2, ("z",),
    )  # fmt: skip
    assert more.as_dict()["max_closure_gap_m"] == 1e-6 and more.repaired


def test_validate_ring_not_closed_message_has_full_precision() -> None:
    """The model's own check is exact (importers apply the closure tolerance first); it prints what it got."""
    ring = ((0.0, -48.695541), (2.0, -48.695541), (2.0, -46.0), (0.0, -46.0), (0.0, -48.69554))
    with pytest.raises(MapError) as info:
        validate_ring(ring)
    assert "its last vertex (0.0, -48.69554) is 1e-06 m from its first (0.0, -48.695541)" in str(info.value)
