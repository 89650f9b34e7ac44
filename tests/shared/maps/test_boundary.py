"""The derived outer boundary (shared/maps/boundary.py), seen through the reference maps and
polygon-text rings: largest walking area inside the bounding box or the enclosing wall."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from shared.maps.polygon_text import read_polygon_txt
from tests.factories import KIT_MAP_FILES, KIT_MAPS, needs_kit_maps, txt_square

REF_MAPS = KIT_MAPS
REF_FILES = KIT_MAP_FILES
needs_ref = needs_kit_maps
square = txt_square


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


@needs_ref
@pytest.mark.parametrize("path", REF_FILES, ids=lambda p: p.stem)
def test_reference_map_imports_with_expected_area_and_bounds(path: Path) -> None:
    m = read_polygon_txt(path)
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
def test_keyhole_wall_outside_is_not_free() -> None:
    m = read_polygon_txt(REF_MAPS / "square.txt")
    assert not m.contains(0.5, 10.0)  # inside the 1 m thick wall
    assert m.contains(10.0, 10.0) and not m.contains(6.0, 6.0)  # hall free, pillar not
    lab = read_polygon_txt(REF_MAPS / "povo1LabEntrance.txt")
    assert lab.contains(20.0, 15.5)  # the corridor
    assert not lab.contains(18.0, 10.0) and not lab.contains(18.0, 20.0)  # behind the corridor walls


@needs_ref
def test_povo1_floor1_is_one_building() -> None:
    m = read_polygon_txt(REF_MAPS / "Povo1_floor1.txt")
    assert len(m.obstacles) == 109
    assert m.contains(40.0, 14.0) and not m.contains(40.0, 25.0)  # corridor vs inner courtyard block


def test_enclosing_wall_with_thin_slit_ring() -> None:
    ring = [(0, 0), (0, 20), (20, 20), (20, 0), (1, 0), (1, 1), (19, 1), (19, 19), (1, 19), (1, 1), (1, 0), (0, 0)]
    txt = f"{len(ring)}\n" + "\n".join(f"{x} {y}" for x, y in ring) + "\n" + square(5, 5, 2)
    m = read_polygon_txt(txt)
    assert m.free_area == pytest.approx(18 * 18 - 4)
    assert not m.contains(0.5, 0.5)
