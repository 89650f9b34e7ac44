"""GeoJSON reader and lossless writer (shared/maps/geojson.py)."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from shared.maps.geojson import read_geojson, to_geojson, write_geojson
from shared.maps.loading import load_bundled, read_map
from shared.maps.model import MapError
from shared.maps.polygon_text import read_polygon_txt
from tests.factories import FAST_HYPOTHESIS as FAST
from tests.factories import KIT_MAP_FILES, MAP_JSON_VALUES, needs_kit_maps, only_map_error
from tests.factories import TWO_BLOCKS_TXT as TWO_BLOCKS

REF_FILES = KIT_MAP_FILES
needs_ref = needs_kit_maps


@needs_ref
@pytest.mark.parametrize("path", REF_FILES, ids=lambda p: p.stem)
def test_geojson_round_trip_is_lossless(path: Path, tmp_path: Path) -> None:
    m = read_map(path)
    back = read_geojson(to_geojson(m))
    assert back == m and back.content_hash() == m.content_hash()
    f = write_geojson(m, tmp_path / f"{path.stem}.geojson")
    again = read_map(f)
    assert again == m and again.content_hash() == m.content_hash()


def test_bundled_round_trip_and_hash() -> None:
    for name in ("cross", "povo2Atrium"):
        m = load_bundled(name)
        assert load_bundled(name).content_hash() == m.content_hash()
        back = read_geojson(json.loads(json.dumps(to_geojson(m))))
        assert back == m and back.content_hash() == m.content_hash()


def sample_geojson() -> dict[str, Any]:
    m = load_bundled("povo2Atrium")
    return to_geojson(m)


def test_geojson_structure_and_properties() -> None:
    g = sample_geojson()
    assert g["type"] == "FeatureCollection" and g["name"] == "povo2Atrium"
    kinds = [f["properties"]["kind"] for f in g["features"]]
    assert kinds.count("wall") == 1 and kinds.count("marker") == 25 and kinds.count("danger") == 1
    marker = next(f for f in g["features"] if f["properties"]["kind"] == "marker")
    assert set(marker["properties"]) == {"kind", "id", "theta"} and marker["geometry"]["type"] == "Point"
    json.dumps(g, allow_nan=False)  # strictly valid JSON


def test_geojson_without_wall_derives_boundary_and_accepts_multipolygon_and_3d() -> None:
    feats = [
        {
            "type": "Feature",
            "properties": {"kind": "obstacle", "name": "blocks"},
            "geometry": {
                "type": "MultiPolygon",
                "coordinates": [
                    [[[0, 0, 1], [2, 0, 1], [2, 2, 1], [0, 2, 1], [0, 0, 1]]],
                    [[[5, 5], [7, 5], [7, 7], [5, 7], [5, 5]]],
                ],
            },
        }
    ]
    m = read_geojson({"type": "FeatureCollection", "features": feats})
    assert len(m.obstacles) == 2 and not m.boundary_explicit
    assert m.free_area == pytest.approx(41)
    assert m == read_polygon_txt(TWO_BLOCKS)


def _mutate(path: list[Any], value: Any) -> dict[str, Any]:
    g = copy.deepcopy(sample_geojson())
    node: Any = g
    for k in path[:-1]:
        node = node[k]
    if value is _DELETE:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return g


_DELETE = object()


WALL, OBST, DANGER, PLACE, MARK = 0, 1, 5, 6, 12  # feature indexes in sample_geojson()


@pytest.mark.parametrize(
    ("path", "value", "reason"),
    [
        (["type"], "Feature", "must be a FeatureCollection"),
        (["features"], {}, "'features' list"),
        (["name"], "", "'name' must be a non-empty string"),
        (["meta"], {"a": 1}, "strings to strings"),
        (["features", OBST, "type"], "Thing", "\"type\": \"Feature\""),
        (["features", OBST, "properties"], None, "'properties' object"),
        (["features", OBST, "properties", "kind"], "chair", "unknown kind 'chair'"),
        (["features", OBST, "properties", "kind"], _DELETE, "missing properties.kind"),
        (["features", OBST, "geometry"], None, "needs a geometry"),
        (["features", OBST, "geometry", "type"], "LineString", "'LineString' is not allowed"),
        (["features", PLACE, "geometry", "type"], "Polygon", "'Polygon' is not allowed.*Point"),
        (["features", WALL, "geometry", "type"], "MultiPolygon", "not allowed"),
        (["features", OBST, "geometry", "coordinates"], [], "non-empty list of rings"),
        (["features", OBST, "geometry", "coordinates", 0, 0], [1], "position must be \\[x, y\\]"),
        (["features", OBST, "geometry", "coordinates", 0, 0], ["a", 1], "position must be"),
        (["features", OBST, "geometry", "coordinates", 0, 0], [True, 1], "position must be"),
        (["features", OBST, "geometry", "coordinates", 0, 0], [1e400, 1], "finite"),
        (["features", OBST, "geometry", "coordinates", 0, -1], [123, 456], "not closed"),
        (["features", WALL, "properties", "explicit"], "yes", "'explicit' must be true or false"),
        (["features", DANGER, "properties", "name"], _DELETE, "danger zone needs a non-empty 'name'"),
        (["features", PLACE, "properties", "name"], 5, "place needs a non-empty 'name'"),
        (["features", PLACE, "geometry", "coordinates"], [100.0, 100.0], "not in the free space"),
        (["features", MARK, "properties", "id"], "21", "integer 'id'"),
        (["features", MARK, "properties", "theta"], "north", "'theta' must be a finite number"),
        (["features", MARK, "properties", "id"], 22, "duplicate marker id 22"),
    ],
)
def test_geojson_rejections(path: list[Any], value: Any, reason: str) -> None:
    g = _mutate(path, value)
    with pytest.raises(MapError, match=reason):
        read_geojson(g)


def test_geojson_sample_indexes_are_what_the_table_assumes() -> None:
    kinds = [f["properties"]["kind"] for f in sample_geojson()["features"]]
    assert (kinds[WALL], kinds[OBST], kinds[DANGER], kinds[PLACE], kinds[MARK]) == (
        "wall", "obstacle", "danger", "place", "marker",
    )  # fmt: skip


def test_geojson_more_rejections() -> None:
    g = sample_geojson()
    g["features"].append(copy.deepcopy(g["features"][0]))
    with pytest.raises(MapError, match="more than one wall"):
        read_geojson(g)
    g = sample_geojson()
    ring = g["features"][OBST]["geometry"]["coordinates"][0]
    g["features"][OBST]["geometry"]["coordinates"].append(ring)
    with pytest.raises(MapError, match="holes are not supported"):
        read_geojson(g)
    with pytest.raises(MapError, match="invalid JSON") as info:
        read_geojson('{"type": "FeatureCollection",\n "features": [\n ,]}')
    assert info.value.line == 3
    with pytest.raises(MapError, match="constant NaN"):
        read_geojson('{"type": "FeatureCollection", "features": [], "x": NaN}')
    with pytest.raises(MapError, match="FeatureCollection"):
        read_geojson("[1, 2]")
    with pytest.raises(MapError, match="no obstacles and no wall"):
        read_geojson({"type": "FeatureCollection", "features": []})


# ---------------------------------------------------------------------- garbage in → MapError only
@FAST
@given(st.one_of(st.binary(max_size=300), st.text(max_size=300)))
def test_random_input_geojson(data: bytes | str) -> None:
    if isinstance(data, str) and "\n" not in data:
        data = data + "\n"  # a one-line str could name a file; keep it content
    only_map_error(read_geojson, data)


@FAST
@given(MAP_JSON_VALUES)
def test_random_json_structures_geojson(obj: Any) -> None:
    only_map_error(read_geojson, json.dumps(obj) + "\n")


# ---------------------------------------------------------------------- real exports: closure to within rounding
def test_geojson_rings_closed_to_a_micrometre_import_and_open_ones_name_the_gap() -> None:
    g = sample_geojson()
    ring = g["features"][OBST]["geometry"]["coordinates"][0]
    exact = read_geojson(g)
    ring[-1] = [ring[0][0] + 1e-6, ring[0][1]]
    ring.insert(2, list(ring[1]))  # and a zero-length edge
    m = read_geojson(g)
    assert m == exact and m.content_hash() == exact.content_hash()
    rep = m.import_report
    assert rep is not None and rep.source_format == "geojson" and rep.rings == 1 + 4 + 1  # wall, obstacles, danger
    assert (rep.rings_closed, rep.duplicate_vertices) == (1, 1)
    assert rep.notes == ("feature #2 (obstacle): closed (gap 1e-06 m)", "feature #2 (obstacle): 1 duplicate vertices merged")
    assert exact.import_report is not None and not exact.import_report.repaired
    ring[-1] = [ring[0][0], ring[0][1] + 0.05]
    with pytest.raises(MapError) as info:
        read_geojson(g)
    assert info.value.reason.startswith("feature #2 (obstacle): ring is not closed: its last vertex (")
    assert "is 0.05 m from its first" in info.value.reason and "tolerance_m = 0.001 m" in info.value.reason


def test_the_writer_exports_the_repaired_rings() -> None:
    txt = "5\n0 0\n2 0\n2 2\n0 2\n0 0.0000004\n" + TWO_BLOCKS.split("\n", 6)[6]
    m = read_polygon_txt(txt)
    assert m.import_report.rings_closed == 1  # type: ignore[union-attr]
    g = to_geojson(m)
    assert "import_report" not in g  # not content: the stored GeoJSON is the repaired map
    ring = g["features"][1]["geometry"]["coordinates"][0]
    assert ring[0] == ring[-1] == [0.0, 0.0]
