"""Markers JSON, the places sidecar and the with_* editors (shared/maps/sidecars.py)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import shapely
from hypothesis import given
from hypothesis import strategies as st

from shared.maps.loading import load_bundled, read_map
from shared.maps.model import MapError, Marker, Place
from shared.maps.polygon_text import read_polygon_txt
from shared.maps.sidecars import read_markers_json, with_danger_zones, with_markers, with_places
from tests.factories import FAST_HYPOTHESIS as FAST
from tests.factories import KIT_MAPS, MAP_JSON_VALUES, needs_kit_maps, only_map_error
from tests.factories import TWO_BLOCKS_TXT as TWO_BLOCKS

REF_MAPS = KIT_MAPS
needs_ref = needs_kit_maps


@needs_ref
def test_reference_markers_lie_in_atrium_free_space() -> None:
    atrium = read_polygon_txt(REF_MAPS / "povo2Atrium.txt")
    markers = read_markers_json(REF_MAPS / "povo2Atrium_markers.json")
    assert len(markers) == 25
    xs, ys = np.array([m.x for m in markers]), np.array([m.y for m in markers])
    assert atrium.contains(xs, ys).all()
    # and with room to spare: ≥ 0.5 m from every wall and obstacle, with no shift applied
    assert shapely.contains_xy(atrium.inflated_free_space(0.5), xs, ys).all()


def test_content_hash_changes_when_a_place_is_added() -> None:
    m = load_bundled("cross")
    m2 = with_places(m, [("corner", 9.0, 9.0)])
    assert m2.place("corner") == Place("corner", 9.0, 9.0)
    assert m2.content_hash() != m.content_hash()
    assert with_places(m, []).content_hash() == m.content_hash()
    with pytest.raises(MapError, match="not in the free space"):
        with_places(m, [{"name": "in_block", "x": 2.0, "y": 2.0}])
    with pytest.raises(MapError, match="duplicate place name 'west'"):
        with_places(m, [Place("west", 1.5, 10.0)])


def test_with_markers_offset_and_danger_zones() -> None:
    m = read_polygon_txt(TWO_BLOCKS)
    m2 = with_markers(m, [Marker(3, 1.0, 4.0, 0.0)], offset=(0.5, -0.5))
    assert m2.markers == (Marker(3, 1.5, 3.5, 0.0),)
    with pytest.raises(MapError, match="outside the map boundary"):
        with_markers(m, [Marker(3, 1.0, 4.0, 0.0)], offset=(50.0, 0.0))
    from shared.maps.model import DangerZone

    m3 = with_danger_zones(m, [DangerZone("ramp", ((3, 3), (4, 3), (4, 4), (3, 4), (3, 3)))])
    assert m3.in_danger_zone(3.5, 3.5)


def test_markers_json_forms_and_rejections(tmp_path: Path) -> None:
    one = {"id": 5, "theta": 0.5, "x": 1, "y": 2}
    assert read_markers_json({"cmd": "set_qr_pos", "value": [one]}) == (Marker(5, 1.0, 2.0, 0.5),)
    assert read_markers_json([{"id": 5, "x": 1, "y": 2}]) == (Marker(5, 1.0, 2.0, 0.0),)
    p = tmp_path / "m.json"
    p.write_text(json.dumps({"cmd": "set_qr_pos", "value": [one]}))
    assert read_markers_json(p)[0].id == 5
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
            read_markers_json(obj)  # type: ignore[arg-type]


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
    m = read_map(tmp_path / "b.txt")
    assert m.place("middle").x == 3.5 and m.danger_zones[0].name == "step" and m.marker(1) is not None
    assert read_map(tmp_path / "b.txt", sidecars=False).places == ()
    (tmp_path / "b.places.json").write_text('{"places": [{"name": "wall", "x": 1, "y": 1}]}')
    with pytest.raises(MapError, match="'wall' at \\(1, 1\\) is not in the free space"):
        read_map(tmp_path / "b.txt")


# ---------------------------------------------------------------------- garbage in → MapError only
@FAST
@given(st.one_of(st.binary(max_size=300), st.text(max_size=300)))
def test_random_input_markers(data: bytes | str) -> None:
    if isinstance(data, str) and "\n" not in data:
        data = data + "\n"  # a one-line str could name a file; keep it content
    only_map_error(read_markers_json, data)


@FAST
@given(MAP_JSON_VALUES)
def test_random_json_structures_markers(obj: Any) -> None:
    only_map_error(read_markers_json, json.dumps(obj) + "\n")


def test_sidecar_danger_zone_rings_get_the_closure_tolerance(tmp_path: Path) -> None:
    (tmp_path / "b.txt").write_text(TWO_BLOCKS)
    zone = [[3, 0], [4, 0], [4, 1], [3, 1], [3, 0.0000005]]
    (tmp_path / "b.places.json").write_text(json.dumps({"danger_zones": [{"name": "step", "ring": zone}]}))
    m = read_map(tmp_path / "b.txt")
    assert m.danger_zones[0].ring[-1] == (3.0, 0.0)
    rep = m.import_report
    assert rep is not None and rep.source_format == "polygon-text" and rep.rings == 3 and rep.rings_closed == 1
    assert rep.notes == ("danger zone 'step': closed (gap 5e-07 m)",)
    zone[-1] = [3, 0.2]
    (tmp_path / "b.places.json").write_text(json.dumps({"danger_zones": [{"name": "step", "ring": zone}]}))
    with pytest.raises(MapError, match="danger zone 'step': ring is not closed: .* is 0.2 m from its first") as info:
        read_map(tmp_path / "b.txt")
    assert info.value.file == str(tmp_path / "b.places.json")


def test_editors_keep_the_import_report() -> None:
    m = read_polygon_txt("5\n0 0\n2 0\n2 2\n0 2\n0 0.000001\n" + TWO_BLOCKS.split("\n", 6)[6])
    m2 = with_places(m, [("middle", 3.5, 3.5)])
    assert m2.import_report == m.import_report and m2.import_report is not None
