"""Importers / exporter of shared/maps/io.py: reference maps, GeoJSON, ROS, markers, garbage."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.factories import KIT_MAPS
import shapely
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shared.maps import io as map_io
from shared.maps.model import FloorMap, MapError, Marker, Place

REF_MAPS = KIT_MAPS
REF_FILES = sorted(REF_MAPS.glob("*.txt")) if REF_MAPS.is_dir() else []
needs_ref = pytest.mark.skipif(not REF_FILES, reason="reference data ../shared/data/maps not present")

# free area (m²) and bounds of every reference map under the importer's documented rule
EXPECTED = {
    "cross": (144.0, (0.0, 0.0, 20.0, 20.0)),
    "square": (320.0, (1.0, 1.0, 19.0, 19.0)),
    "void": (324.0, (1.0, 1.0, 19.0, 19.0)),
    "test": (92.0, (2.0, 2.0, 18.0, 12.0)),
    "povo2Atrium": (95.795, (-5.0, -5.0, 9.7, 7.9)),
    "povo2Elevators": (84.0, (-11.0, -1.0, 0.0, 10.0)),
    "povo1LabEntrance": (64.57, (16.0, 7.5, 28.1, 22.0)),
    "Povo1_floor1": (2879.055, (0.436415, 0.436415, 85.100907, 48.87847)),
}

CROSS_TXT = (REF_MAPS / "cross.txt") if REF_MAPS.is_dir() else None


def square(x0: float, y0: float, size: float) -> str:
    pts = [(x0, y0), (x0 + size, y0), (x0 + size, y0 + size), (x0, y0 + size), (x0, y0)]
    return "5\n" + "\n".join(f"{x} {y}" for x, y in pts) + "\n"


TWO_BLOCKS = square(0, 0, 2) + square(5, 5, 2)  # 7 x 7 box, two 2 x 2 blocks → 41 m²


# ---------------------------------------------------------------------- reference maps
@needs_ref
@pytest.mark.parametrize("path", REF_FILES, ids=lambda p: p.stem)
def test_reference_map_imports_with_expected_area_and_bounds(path: Path) -> None:
    m = map_io.read_polygon_txt(path)
    assert m.name == path.stem
    assert m.free_area > 0
    assert m.free_space.geom_type == "Polygon"  # one connected walking area
    area, bounds = EXPECTED[path.stem]
    assert m.free_area == pytest.approx(area, abs=1e-3)
    assert m.bounds == pytest.approx(bounds, abs=1e-6)
    # the boundary never reaches beyond the file's own extent
    pts = np.array([p for ring in m.obstacles for p in ring])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    assert lo[0] <= bounds[0] and lo[1] <= bounds[1] and hi[0] >= bounds[2] and hi[1] >= bounds[3]


@needs_ref
@pytest.mark.parametrize("path", REF_FILES, ids=lambda p: p.stem)
def test_geojson_round_trip_is_lossless(path: Path, tmp_path: Path) -> None:
    m = map_io.read_map(path)
    back = map_io.read_geojson(map_io.to_geojson(m))
    assert back == m and back.content_hash() == m.content_hash()
    f = map_io.write_geojson(m, tmp_path / f"{path.stem}.geojson")
    again = map_io.read_map(f)
    assert again == m and again.content_hash() == m.content_hash()


@needs_ref
def test_keyhole_wall_outside_is_not_free() -> None:
    m = map_io.read_polygon_txt(REF_MAPS / "square.txt")
    assert not m.contains(0.5, 10.0)  # inside the 1 m thick wall
    assert m.contains(10.0, 10.0) and not m.contains(6.0, 6.0)  # hall free, pillar not
    lab = map_io.read_polygon_txt(REF_MAPS / "povo1LabEntrance.txt")
    assert lab.contains(20.0, 15.5)  # the corridor
    assert not lab.contains(18.0, 10.0) and not lab.contains(18.0, 20.0)  # behind the corridor walls


@needs_ref
def test_povo1_floor1_is_one_building() -> None:
    m = map_io.read_polygon_txt(REF_MAPS / "Povo1_floor1.txt")
    assert len(m.obstacles) == 109
    assert m.contains(40.0, 14.0) and not m.contains(40.0, 25.0)  # corridor vs inner courtyard block


@needs_ref
def test_reference_markers_lie_in_atrium_free_space() -> None:
    atrium = map_io.read_polygon_txt(REF_MAPS / "povo2Atrium.txt")
    markers = map_io.read_markers_json(REF_MAPS / "povo2Atrium_markers.json")
    assert len(markers) == 25
    xs, ys = np.array([m.x for m in markers]), np.array([m.y for m in markers])
    assert atrium.contains(xs, ys).all()
    # and with room to spare: ≥ 0.5 m from every wall and obstacle, with no shift applied
    assert shapely.contains_xy(atrium.inflated_free_space(0.5), xs, ys).all()


# ---------------------------------------------------------------------- bundled maps
def test_bundled_atrium_has_markers_places_and_danger_zone() -> None:
    m = map_io.load_bundled("povo2Atrium")
    assert len(m.markers) == 25 and {mk.id for mk in m.markers} >= {21, 40, 60, 64}
    assert m.contains([mk.x for mk in m.markers], [mk.y for mk in m.markers]).all()
    assert len(m.places) >= 4 and all(m.contains(p.x, p.y) for p in m.places)
    assert [d.name for d in m.danger_zones] == ["stairs"]
    assert m.in_danger_zone(8.5, 5.5)
    assert m.free_area == pytest.approx(95.795)


def test_bundled_cross_places_and_area() -> None:
    m = map_io.load_bundled("cross")
    assert m.free_area == pytest.approx(400 - 4 * 64)
    assert {p.name for p in m.places} == {"centre", "west", "east", "north", "south"}
    assert m.place("west").x < m.place("centre").x < m.place("east").x
    assert m.place("south").y < m.place("centre").y < m.place("north").y
    clear = m.inflated_free_space(0.5)
    assert all(shapely.contains_xy(clear, p.x, p.y) for p in m.places)
    with pytest.raises(MapError, match="unknown bundled map 'nope'"):
        map_io.load_bundled("nope")


def test_bundled_round_trip_and_hash() -> None:
    for name in ("cross", "povo2Atrium"):
        m = map_io.load_bundled(name)
        assert map_io.load_bundled(name).content_hash() == m.content_hash()
        back = map_io.read_geojson(json.loads(json.dumps(map_io.to_geojson(m))))
        assert back == m and back.content_hash() == m.content_hash()


def test_content_hash_changes_when_a_place_is_added() -> None:
    m = map_io.load_bundled("cross")
    m2 = map_io.with_places(m, [("corner", 9.0, 9.0)])
    assert m2.place("corner") == Place("corner", 9.0, 9.0)
    assert m2.content_hash() != m.content_hash()
    assert map_io.with_places(m, []).content_hash() == m.content_hash()
    with pytest.raises(MapError, match="not in the free space"):
        map_io.with_places(m, [{"name": "in_block", "x": 2.0, "y": 2.0}])
    with pytest.raises(MapError, match="duplicate place name 'west'"):
        map_io.with_places(m, [Place("west", 1.5, 10.0)])


def test_with_markers_offset_and_danger_zones() -> None:
    m = map_io.read_polygon_txt(TWO_BLOCKS)
    m2 = map_io.with_markers(m, [Marker(3, 1.0, 4.0, 0.0)], offset=(0.5, -0.5))
    assert m2.markers == (Marker(3, 1.5, 3.5, 0.0),)
    with pytest.raises(MapError, match="outside the map boundary"):
        map_io.with_markers(m, [Marker(3, 1.0, 4.0, 0.0)], offset=(50.0, 0.0))
    from shared.maps.model import DangerZone

    m3 = map_io.with_danger_zones(m, [DangerZone("ramp", ((3, 3), (4, 3), (4, 4), (3, 4), (3, 3)))])
    assert m3.in_danger_zone(3.5, 3.5)


# ---------------------------------------------------------------------- polygon text
def test_text_and_bytes_sources_and_comments() -> None:
    m = map_io.read_polygon_txt(TWO_BLOCKS, name="blocks")
    assert m.name == "blocks" and m.free_area == pytest.approx(49 - 8)
    assert not m.boundary_explicit
    crlf = ("# two blocks\r\n\r\n" + TWO_BLOCKS.replace("\n", "  # c\r\n")).encode()
    assert map_io.read_polygon_txt(crlf).obstacles == m.obstacles
    assert map_io.read_polygon_txt(TWO_BLOCKS).name == "unnamed"


def test_enclosing_wall_with_thin_slit_ring() -> None:
    ring = [(0, 0), (0, 20), (20, 20), (20, 0), (1, 0), (1, 1), (19, 1), (19, 19), (1, 19), (1, 1), (1, 0), (0, 0)]
    txt = f"{len(ring)}\n" + "\n".join(f"{x} {y}" for x, y in ring) + "\n" + square(5, 5, 2)
    m = map_io.read_polygon_txt(txt)
    assert m.free_area == pytest.approx(18 * 18 - 4)
    assert not m.contains(0.5, 0.5)


def block(*rows: str) -> str:
    return "\n".join(rows) + "\n"


@pytest.mark.parametrize(
    ("text", "reason", "line"),
    [
        ("", "empty map", None),
        ("\n  \n# only a comment\n", "empty map", None),
        (block("5", "0 0", "0 1", "1 1", "1 0", "0 0.5"), "not closed", 6),
        (block("5", "0 0", "0 1", "1 1", "0 0"), "truncated file.*declares 5 vertices.*after 4", 5),
        (block("4", "0 0", "0 1", "1 1", "0 0", "0 5"), "expected a vertex count.*too few vertices", 6),
        (block("6", "0 0", "0 1", "1 1", "0 0", "5", "0 0"), "vertex count mismatch.*declares 6.*only 4", 6),
        (block("x"), "vertex count 'x' is not an integer", 1),
        (block("4.0"), "not an integer", 1),
        (block("0"), "must be positive, got 0", 1),
        (block("-3", "0 0"), "must be positive, got -3", 1),
        (block("3", "0 0", "0 1", "0 0"), "at least 4 vertices", 1),
        (block("4", "0 0", "0 a", "1 1", "0 0"), "non-numeric coordinate 'a'", 3),
        (block("4", "0 0", "0 1 2", "1 1", "0 0"), "expected a vertex 'x y', found 3 tokens", 3),
        (block("4", "0 0", "nan 1", "1 1", "0 0"), "not finite", 3),
        (block("4", "0 0", "inf 1", "1 1", "0 0"), "not finite", 3),
        (block("5", "0 0", "2 2", "2 0", "0 2", "0 0"), "self-intersecting", 1),
        (block("4", "0 0", "1 0", "2 0", "0 0"), "zero area", 1),
        (block("5 5"), "expected a vertex count", 1),
        (square(0, 0, 2), "no free space", None),
        (square(0, 0, 1) + square(4000, 0, 1), "max_extent_m", None),
    ],
)
def test_polygon_text_rejections(text: str, reason: str, line: int | None) -> None:
    with pytest.raises(MapError, match=reason) as info:
        map_io.read_polygon_txt(text)
    assert info.value.line == line
    if line is not None:
        assert f"line {line}" in str(info.value)


def test_polygon_file_errors_name_the_file(tmp_path: Path) -> None:
    p = tmp_path / "bad.txt"
    p.write_text(block("4", "0 0", "0 a", "1 1", "0 0"))
    with pytest.raises(MapError) as info:
        map_io.read_polygon_txt(p)
    assert str(info.value).startswith(f"{p}:3: non-numeric")
    with pytest.raises(MapError, match="no such file"):
        map_io.read_polygon_txt(tmp_path / "missing.txt")
    with pytest.raises(MapError, match="no such file"):
        map_io.read_polygon_txt(str(tmp_path / "missing.txt"))
    (tmp_path / "bin.txt").write_bytes(b"5\n\x00\x01")
    with pytest.raises(MapError, match="NUL"):
        map_io.read_polygon_txt(tmp_path / "bin.txt")
    with pytest.raises(MapError, match="not UTF-8"):
        map_io.read_polygon_txt(b"5\n\xff\xfe")


def test_max_vertices_is_checked_before_reading(monkeypatch: pytest.MonkeyPatch) -> None:
    from shared import settings

    monkeypatch.setenv("HUMANAV_MAPS__MAX_VERTICES", "8")
    settings.get_settings.cache_clear()
    try:
        with pytest.raises(MapError, match="max_vertices = 8") as info:
            map_io.read_polygon_txt(TWO_BLOCKS)
        assert info.value.line == 7
    finally:
        monkeypatch.delenv("HUMANAV_MAPS__MAX_VERTICES")
        settings.get_settings.cache_clear()


# ---------------------------------------------------------------------- GeoJSON
def sample_geojson() -> dict[str, Any]:
    m = map_io.load_bundled("povo2Atrium")
    return map_io.to_geojson(m)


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
    m = map_io.read_geojson({"type": "FeatureCollection", "features": feats})
    assert len(m.obstacles) == 2 and not m.boundary_explicit
    assert m.free_area == pytest.approx(41)
    assert m == map_io.read_polygon_txt(TWO_BLOCKS)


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
        map_io.read_geojson(g)


def test_geojson_sample_indexes_are_what_the_table_assumes() -> None:
    kinds = [f["properties"]["kind"] for f in sample_geojson()["features"]]
    assert (kinds[WALL], kinds[OBST], kinds[DANGER], kinds[PLACE], kinds[MARK]) == (
        "wall", "obstacle", "danger", "place", "marker",
    )  # fmt: skip


def test_geojson_more_rejections() -> None:
    g = sample_geojson()
    g["features"].append(copy.deepcopy(g["features"][0]))
    with pytest.raises(MapError, match="more than one wall"):
        map_io.read_geojson(g)
    g = sample_geojson()
    ring = g["features"][OBST]["geometry"]["coordinates"][0]
    g["features"][OBST]["geometry"]["coordinates"].append(ring)
    with pytest.raises(MapError, match="holes are not supported"):
        map_io.read_geojson(g)
    with pytest.raises(MapError, match="invalid JSON") as info:
        map_io.read_geojson('{"type": "FeatureCollection",\n "features": [\n ,]}')
    assert info.value.line == 3
    with pytest.raises(MapError, match="constant NaN"):
        map_io.read_geojson('{"type": "FeatureCollection", "features": [], "x": NaN}')
    with pytest.raises(MapError, match="FeatureCollection"):
        map_io.read_geojson("[1, 2]")
    with pytest.raises(MapError, match="no obstacles and no wall"):
        map_io.read_geojson({"type": "FeatureCollection", "features": []})


# ---------------------------------------------------------------------- ROS map_server
RES = 0.1


def room_grid() -> np.ndarray:
    """12 x 10 m image (0.1 m cells): unknown margin, 8 x 10 m walled room, 1 x 1 m pillar."""
    img = np.full((100, 120), 205, np.uint16)  # unknown (p ≈ 0.2)
    img[10:90, 10:110] = 254  # free
    img[10:90, 10:12] = img[10:90, 108:110] = 0  # walls 0.2 m
    img[10:12, 10:110] = img[88:90, 10:110] = 0
    img[40:50, 50:60] = 0  # pillar: x 5..6, y 5..6 in image coordinates
    return img


def pgm_p5(img: np.ndarray, maxval: int = 255) -> bytes:
    h, w = img.shape
    body = img.astype(np.uint8).tobytes() if maxval < 256 else img.astype(">u2").tobytes()
    return b"P5\n# made by a test\n%d %d\n%d\n" % (w, h, maxval) + body


def pgm_p2(img: np.ndarray, maxval: int) -> bytes:
    h, w = img.shape
    rows = "\n".join(" ".join(str(int(v)) for v in r) for r in img)
    return f"P2\n{w} {h}\n# comment\n{maxval}\n{rows}\n".encode()


def ros_yaml(image: str = "room.pgm", **over: Any) -> str:
    fields: dict[str, Any] = {
        "image": image,
        "resolution": RES,
        "origin": [-1.0, -2.0, 0.0],
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.196,
    }
    fields.update(over)
    return "\n".join(f"{k}: {json.dumps(v)}" for k, v in fields.items() if v is not _DELETE) + "\n"


ROOM_FREE = 9.6 * 7.6 - 1.0  # interior of the walls minus the pillar


def write_ros(tmp_path: Path, pgm: bytes, **over: Any) -> Path:
    (tmp_path / "room.pgm").write_bytes(pgm)
    y = tmp_path / "room.yaml"
    y.write_text(ros_yaml(**over))
    return y


def test_ros_room_with_pillar(tmp_path: Path) -> None:
    m = map_io.read_ros_yaml(write_ros(tmp_path, pgm_p5(room_grid())))
    assert m.name == "room" and m.boundary_explicit
    assert m.free_area == pytest.approx(ROOM_FREE, rel=0.01)
    assert m.bounds == pytest.approx((-1.0, -2.0, 11.0, 8.0))
    # image row r (top = 0) spans y = origin_y + (100 - r - 1 .. 100 - r) * res
    assert not m.contains(-1.0 + 5.5, -2.0 + 5.5)  # pillar centre
    assert m.contains(-1.0 + 3.0, -2.0 + 5.5)  # beside the pillar
    assert not m.contains(-1.0 + 0.5, -2.0 + 0.5)  # unknown margin is an obstacle
    assert m.obstacles and all(r[0] == r[-1] for r in m.obstacles)
    assert dict(m.meta)["resolution"] == "0.1"
    back = map_io.read_geojson(map_io.to_geojson(m))
    assert back == m and back.content_hash() == m.content_hash()
    assert map_io.read_map(tmp_path / "room.yaml") == m


@pytest.mark.parametrize("variant", ["p5_16bit", "p2_8bit", "p2_16bit", "negate", "png"])
def test_ros_image_variants_agree(tmp_path: Path, variant: str) -> None:
    img = room_grid()
    over: dict[str, Any] = {}
    if variant == "p5_16bit":
        pgm = pgm_p5(img * 257, 65535)
    elif variant == "p2_8bit":
        pgm = pgm_p2(img, 255)
    elif variant == "p2_16bit":
        pgm = pgm_p2(img * 257, 65535)
    elif variant == "negate":
        pgm, over = pgm_p5(255 - img), {"negate": 1}
    else:
        import io

        from PIL import Image

        buf = io.BytesIO()
        Image.fromarray(img.astype(np.uint8)).save(buf, format="PNG")
        pgm = buf.getvalue()
    m = map_io.read_ros_yaml(write_ros(tmp_path, pgm, **over))
    assert m.free_area == pytest.approx(ROOM_FREE, rel=0.01)
    assert not m.contains(4.5, 3.5)


def test_ros_origin_yaw_rotates_the_map() -> None:
    m = map_io.read_ros_bytes(ros_yaml(origin=[0.0, 0.0, math.pi / 2]).encode(), pgm_p5(room_grid()), "rot")
    assert m.bounds == pytest.approx((-10.0, 0.0, 0.0, 12.0), abs=1e-9)
    assert m.free_area == pytest.approx(ROOM_FREE, rel=0.01)
    assert not m.contains(-5.5, 5.5)  # the pillar, rotated by 90°


def test_ros_room_without_walls_has_no_holes_problem() -> None:
    """A walled room inside unknown space: the obstacle has a hole; rings stay hole-free."""
    m = map_io.read_ros_bytes(ros_yaml().encode(), pgm_p5(room_grid()), "r")
    for ring in m.obstacles:
        assert shapely.Polygon(ring).is_valid
    assert m.name == "r"


@pytest.mark.parametrize(
    ("over", "reason"),
    [
        ({"resolution": _DELETE}, "missing field 'resolution'"),
        ({"resolution": 0}, "'resolution' must be > 0"),
        ({"resolution": "fine"}, "'resolution' must be a finite number"),
        ({"origin": [0, 0, "x"]}, "'origin' must be \\[x, y, yaw\\]"),
        ({"origin": 5}, "'origin' must be"),
        ({"negate": 2}, "'negate' must be 0 or 1"),
        ({"occupied_thresh": 0.1}, "free_thresh.*<= occupied_thresh"),
        ({"free_thresh": -1}, "free_thresh"),
        ({"mode": "raw"}, "mode 'raw' is not supported"),
        ({"image": _DELETE}, "missing field 'image'"),
        ({"resolution": 100.0}, "max_extent_m"),
    ],
)
def test_ros_yaml_field_rejections(tmp_path: Path, over: dict[str, Any], reason: str) -> None:
    y = write_ros(tmp_path, pgm_p5(room_grid()), **over)
    with pytest.raises(MapError, match=reason) as info:
        map_io.read_ros_yaml(y)
    assert info.value.file is not None


@pytest.mark.parametrize(
    ("pgm", "reason"),
    [
        (b"", "image is empty"),
        (b"GIF89a....", "not a PGM image"),
        (b"P6\n2 2\n255\n" + bytes(12), "only grey PGM"),
        (b"P5\n2 2\n", "header truncated"),
        (b"P5\n2 x\n255\n", "bad token"),
        (b"P5\n0 2\n255\n", "must be positive"),
        (b"P5\n2 2\n70000\n" + bytes(8), "maxval 70000"),
        (b"P5\n99999 99999\n255\n", "more than"),
        (b"P5\n4 4\n255\n" + bytes(10), "pixels truncated: 10 bytes, expected 16"),
        (b"P5\n2 2\n255", "one whitespace byte"),
        (b"P2\n2 2\n255\n1 2 3\n", "pixels truncated: 3 values"),
        (b"P2\n2 2\n255\n1 2 3 x\n", "non-negative integers"),
        (b"P2\n2 2\n9\n1 2 3 10\n", "exceeds maxval 9"),
        (b"P5\n2 2\n255\n" + bytes(4), "no free cells"),
        (b"\x89PNG\r\n\x1a\n garbage", "cannot decode image"),
    ],
)
def test_ros_image_rejections(pgm: bytes, reason: str) -> None:
    with pytest.raises(MapError, match=reason):
        map_io.read_ros_bytes(ros_yaml().encode(), pgm, "bad")


def test_ros_missing_image_and_bad_yaml(tmp_path: Path) -> None:
    y = tmp_path / "m.yaml"
    y.write_text(ros_yaml(image="nothere.pgm"))
    with pytest.raises(MapError, match="'nothere.pgm' named by the YAML does not exist") as info:
        map_io.read_ros_yaml(y)
    assert info.value.file == str(y)
    y.write_text("image: [unclosed\nresolution: 0.1\n")
    with pytest.raises(MapError, match="invalid YAML"):
        map_io.read_ros_yaml(y)
    y.write_text("- just\n- a list\n")
    with pytest.raises(MapError, match="must be a mapping"):
        map_io.read_ros_yaml(y)
    with pytest.raises(MapError, match="as bytes"):
        map_io.read_ros_bytes("text", b"", "x")  # type: ignore[arg-type]


# ---------------------------------------------------------------------- markers
def test_markers_json_forms_and_rejections(tmp_path: Path) -> None:
    one = {"id": 5, "theta": 0.5, "x": 1, "y": 2}
    assert map_io.read_markers_json({"cmd": "set_qr_pos", "value": [one]}) == (Marker(5, 1.0, 2.0, 0.5),)
    assert map_io.read_markers_json([{"id": 5, "x": 1, "y": 2}]) == (Marker(5, 1.0, 2.0, 0.0),)
    p = tmp_path / "m.json"
    p.write_text(json.dumps({"cmd": "set_qr_pos", "value": [one]}))
    assert map_io.read_markers_json(p)[0].id == 5
    bad = [
        ({"cmd": "go", "value": []}, "'cmd' must be 'set_qr_pos'"),
        ({"cmd": "set_qr_pos"}, "expected"),
        ([1], "must be an object"),
        ([{"id": "5", "x": 1, "y": 2}], "'id' must be an integer"),
        ([{"id": 5, "x": 1}], "'y' must be a finite number"),
        ([{"id": 5, "x": 1, "y": 2}, {"id": 5, "x": 1, "y": 3}], "duplicate id 5"),
    ]
    for obj, reason in bad:
        with pytest.raises(MapError, match=reason):
            map_io.read_markers_json(obj)  # type: ignore[arg-type]


# ---------------------------------------------------------------------- dispatch, sidecars, plot
def test_read_map_dispatch(tmp_path: Path) -> None:
    (tmp_path / "b.txt").write_text(TWO_BLOCKS)
    m = map_io.read_map(tmp_path / "b.txt")
    assert m.name == "b"
    for suffix in (".geojson", ".json"):
        f = map_io.write_geojson(m, tmp_path / f"b{suffix}")
        assert map_io.read_map(f) == m
    (tmp_path / "q.json").write_text('{"cmd": "set_qr_pos", "value": []}')
    with pytest.raises(MapError, match="markers file, not a map"):
        map_io.read_map(tmp_path / "q.json")
    with pytest.raises(MapError, match="unknown map format '.osm'"):
        map_io.read_map(tmp_path / "b.osm")
    with pytest.raises(MapError, match="give the .yaml"):
        map_io.read_map(tmp_path / "b.pgm")
    (tmp_path / "bad.geojson").write_text('{"type": "Nope"}')
    with pytest.raises(MapError) as info:
        map_io.read_map(tmp_path / "bad.geojson")
    assert info.value.file == str(tmp_path / "bad.geojson")


def test_sidecars_beside_a_text_map(tmp_path: Path) -> None:
    (tmp_path / "b.txt").write_text(TWO_BLOCKS)
    (tmp_path / "b.places.json").write_text(
        json.dumps(
            {
                "places": [{"name": "middle", "x": 3.5, "y": 3.5}],
                "danger_zones": [{"name": "step", "ring": [[3, 0], [4, 0], [4, 1], [3, 1], [3, 0]]}],
            }
        )
    )
    (tmp_path / "b_markers.json").write_text('{"cmd": "set_qr_pos", "value": [{"id": 1, "x": 1, "y": 5, "theta": 0}]}')
    m = map_io.read_map(tmp_path / "b.txt")
    assert m.place("middle").x == 3.5 and m.danger_zones[0].name == "step" and m.marker(1) is not None
    assert map_io.read_map(tmp_path / "b.txt", sidecars=False).places == ()
    (tmp_path / "b.places.json").write_text('{"places": [{"name": "wall", "x": 1, "y": 1}]}')
    with pytest.raises(MapError, match="'wall' at \\(1, 1\\) is not in the free space"):
        map_io.read_map(tmp_path / "b.txt")


def test_plot_map_draws_everything(tmp_path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    m = map_io.load_bundled("povo2Atrium")
    fig, ax = plt.subplots()
    assert map_io.plot_map(m, ax) is ax
    texts = {t.get_text() for t in ax.texts}
    assert {"stairs", "hall", "21", "64"} <= texts
    assert any(p.get_hatch() == "//" for p in ax.patches)
    fig.savefig(tmp_path / "atrium.png")
    assert (tmp_path / "atrium.png").stat().st_size > 1000
    plt.close(fig)


# ---------------------------------------------------------------------- garbage in → MapError only
TOKENS = st.sampled_from(
    ["5", "4", "0", "-1", "3", "12", "0 0", "0 1", "1 1", "1 0", "2 2", "nan 0", "1e308 1e308", "x y", "1 2 3",
     "#c", "", " ", "\t", "1e-300 0", "9999999999999", "0.5 0.5", "\x00", "é"]
)  # fmt: skip
garbage_text = st.lists(TOKENS, max_size=40).map("\n".join)
FAST = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def only_map_error(fn: Any, *args: Any) -> None:
    try:
        result = fn(*args)
    except MapError:
        return
    assert isinstance(result, (FloorMap, tuple))


@FAST
@given(st.binary(max_size=400))
def test_random_bytes_polygon_txt(data: bytes) -> None:
    only_map_error(map_io.read_polygon_txt, data)


@FAST
@given(garbage_text)
def test_random_token_text_polygon_txt(text: str) -> None:
    try:
        m = map_io.read_polygon_txt(text)
    except MapError:
        return
    assert m.free_area > 0  # a map that parses is complete and valid
    assert m.validate() is m


@FAST
@given(st.one_of(st.binary(max_size=300), st.text(max_size=300)))
def test_random_input_geojson_and_markers(data: bytes | str) -> None:
    if isinstance(data, str) and "\n" not in data:
        data = data + "\n"  # a one-line str could name a file; keep it content
    only_map_error(map_io.read_geojson, data)
    only_map_error(map_io.read_markers_json, data)


json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-5, 30) | st.floats(allow_nan=False, width=32) | st.sampled_from(
        ["Feature", "FeatureCollection", "Polygon", "Point", "MultiPolygon", "wall", "obstacle", "danger", "place",
         "marker", "x"]
    ),
    lambda inner: st.lists(inner, max_size=6)
    | st.dictionaries(
        st.sampled_from(["type", "features", "geometry", "properties", "kind", "coordinates", "name", "id", "theta",
                         "meta", "cmd", "value", "x", "y"]),
        inner,
        max_size=6,
    ),
    max_leaves=40,
)  # fmt: skip


@FAST
@given(json_values)
def test_random_json_structures(obj: Any) -> None:
    only_map_error(map_io.read_geojson, json.dumps(obj) + "\n")
    only_map_error(map_io.read_markers_json, json.dumps(obj) + "\n")


@FAST
@given(st.binary(max_size=300), st.binary(max_size=300))
def test_random_bytes_ros(yaml_bytes: bytes, pgm: bytes) -> None:
    only_map_error(map_io.read_ros_bytes, yaml_bytes, pgm, "g")


@FAST
@given(
    st.sampled_from([b"P5", b"P2", b"P5 ", b"P2\n3 3\n255\n", b"P5\n3 3\n65535\n", b"P5\n3 3\n255\n"]),
    st.binary(max_size=80),
)
def test_random_pgm_bodies(head: bytes, body: bytes) -> None:
    only_map_error(map_io.read_ros_bytes, ros_yaml().encode(), head + body, "g")
