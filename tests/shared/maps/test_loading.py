"""Reading maps by path or bundled name (shared/maps/loading.py): dispatch by suffix, bundled maps."""

from __future__ import annotations

from pathlib import Path

import pytest
import shapely

from shared.maps.geojson import write_geojson
from shared.maps.loading import load_bundled, load_map, read_map
from shared.maps.model import MapError
from tests.factories import TWO_BLOCKS_TXT as TWO_BLOCKS


def test_bundled_atrium_has_markers_places_and_danger_zone() -> None:
    m = load_bundled("povo2Atrium")
    assert len(m.markers) == 25 and {mk.id for mk in m.markers} >= {21, 40, 60, 64}
    assert m.contains([mk.x for mk in m.markers], [mk.y for mk in m.markers]).all()
    assert len(m.places) >= 4 and all(m.contains(p.x, p.y) for p in m.places)
    assert [d.name for d in m.danger_zones] == ["stairs"]
    assert m.in_danger_zone(8.5, 5.5)
    assert m.free_area == pytest.approx(95.795)


def test_bundled_cross_places_and_area() -> None:
    m = load_bundled("cross")
    assert m.free_area == pytest.approx(400 - 4 * 64)
    assert {p.name for p in m.places} == {"centre", "west", "east", "north", "south"}
    assert m.place("west").x < m.place("centre").x < m.place("east").x
    assert m.place("south").y < m.place("centre").y < m.place("north").y
    clear = m.inflated_free_space(0.5)
    assert all(shapely.contains_xy(clear, p.x, p.y) for p in m.places)
    with pytest.raises(MapError, match="unknown bundled map 'nope'"):
        load_bundled("nope")


def test_read_map_dispatch(tmp_path: Path) -> None:
    (tmp_path / "b.txt").write_text(TWO_BLOCKS)
    m = read_map(tmp_path / "b.txt")
    assert m.name == "b"
    for suffix in (".geojson", ".json"):
        f = write_geojson(m, tmp_path / f"b{suffix}")
        assert read_map(f) == m
    (tmp_path / "q.json").write_text('{"cmd": "set_qr_pos", "value": []}')
    with pytest.raises(MapError, match="markers file, not a map"):
        read_map(tmp_path / "q.json")
    with pytest.raises(MapError, match="unknown map format '.osm'"):
        read_map(tmp_path / "b.osm")
    with pytest.raises(MapError, match="give the .yaml"):
        read_map(tmp_path / "b.pgm")
    (tmp_path / "bad.geojson").write_text('{"type": "Nope"}')
    with pytest.raises(MapError) as info:
        read_map(tmp_path / "bad.geojson")
    assert info.value.file == str(tmp_path / "bad.geojson")


def test_load_map_bundled_and_errors(tmp_path) -> None:  # type: ignore[no-untyped-def]
    m = load_map("cross")
    assert m.name == "cross" and m.free_area == pytest.approx(144)
    with pytest.raises(MapError, match="bundled maps: cross, povo2Atrium"):
        load_map(tmp_path / "missing.txt")
    p = tmp_path / "room.txt"
    p.write_text("5\n4 4\n6 4\n6 6\n4 6\n4 4\n5\n0 0\n1 0\n1 1\n0 1\n0 0\n")
    assert load_map(p).free_area == pytest.approx(6 * 6 - 4 - 1)
