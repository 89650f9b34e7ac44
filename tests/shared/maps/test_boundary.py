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


@needs_ref
@pytest.mark.parametrize("path", REF_FILES, ids=lambda p: p.stem)
def test_reference_maps_need_no_repair(path: Path) -> None:
    m = read_polygon_txt(path)
    rep = m.import_report
    assert rep is not None and rep.rings == len(m.obstacles) and not rep.repaired


@needs_ref
def test_povo1_floor1_with_micrometre_closures_is_the_same_floor(tmp_path: Path) -> None:
    """The issue's case: a CAD export of a real floor whose closing vertices are off by 1 µm."""
    lines = (REF_MAPS / "Povo1_floor1.txt").read_text().splitlines()
    out, i, block_no = [], 0, 0
    while i < len(lines):
        n = int(lines[i])
        body = lines[i + 1 : i + 1 + n]
        if block_no % 10 == 0:  # 11 of the 109 blocks
            x, y = body[-1].split()
            body[-1] = f"{x} {float(y) - 1e-6:.6f}"
        out += [lines[i], *body]
        i += 1 + n
        block_no += 1
    (tmp_path / "floor.txt").write_text("\n".join(out) + "\n")
    m = read_polygon_txt(tmp_path / "floor.txt")
    assert m.import_report is not None and m.import_report.rings_closed == 11
    assert m.content_hash() == read_polygon_txt(REF_MAPS / "Povo1_floor1.txt").content_hash()
