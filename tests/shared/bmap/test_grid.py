"""Grid: square cells, free fractions, excluded cells, indexing, serialisation."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from shared.bmap.grid import CellGrid, GridError, SquareGrid, cell_index, grid_from_json
from shared.maps.model import FloorMap


def sq(x0: float, y0: float, x1: float, y1: float) -> tuple[tuple[float, float], ...]:
    return ((x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0))


def cross_map() -> FloorMap:
    """The paper's cross: 20 × 20 m, four 8 × 8 m blocks, 4 m corridors."""
    blocks = (sq(0, 0, 8, 8), sq(0, 12, 8, 20), sq(12, 12, 20, 20), sq(12, 0, 20, 8))
    return FloorMap("cross", sq(0, 0, 20, 20), blocks)


def test_cell_index_floor_semantics() -> None:
    assert cell_index(0.0, 0.0, 0.0, 0.0, 1.0) == (0, 0)
    assert cell_index(0.999, 1.0, 0.0, 0.0, 1.0) == (0, 1)
    assert cell_index(-0.1, 2.5, 0.0, 0.0, 1.0) == (-1, 2)
    assert cell_index(3.0, 3.0, 1.0, -1.0, 0.5) == (4, 8)
    with pytest.raises(GridError):
        cell_index(0, 0, 0, 0, 0.0)


def test_cross_grid_valid_cells_and_fractions() -> None:
    g = SquareGrid.from_map(cross_map(), cell_m=1.0, min_free_fraction=0.1)
    assert (g.nx, g.ny) == (20, 20)
    assert (g.origin_x, g.origin_y) == (0.0, 0.0)
    assert int(g.valid.sum()) == 144  # 4 m × 20 m × 2 − 4 × 4 m² overlap
    assert g.free_fraction_2d[10, 10] == pytest.approx(1.0)
    assert g.free_fraction_2d[2, 2] == pytest.approx(0.0)
    assert not g.valid_2d[2, 2] and g.valid_2d[10, 2]
    assert g.free_fraction.sum() == pytest.approx(144.0)
    assert isinstance(g, CellGrid)


def test_partial_cells_and_min_free_fraction() -> None:
    # a 4 × 2 m room whose wall covers x ∈ [0, 0.95] of the first column and half of the second
    fmap = FloorMap("room", sq(0, 0, 4, 2), (sq(0, 0, 0.95, 2), sq(1, 0, 1.5, 2)))
    g = SquareGrid.from_map(fmap, cell_m=1.0, min_free_fraction=0.1)
    assert g.free_fraction_2d[0, 0] == pytest.approx(0.05)
    assert g.free_fraction_2d[0, 1] == pytest.approx(0.5)
    assert not g.valid_2d[0, 0] and g.valid_2d[0, 1]
    g2 = SquareGrid.from_map(fmap, cell_m=1.0, min_free_fraction=0.6)
    assert not g2.valid_2d[0, 1] and g2.valid_2d[0, 2]
    part = g.free_polygon(int(g.flat(1, 0)), fmap)
    assert part.area == pytest.approx(0.5)


def test_other_cell_sizes_cover_the_map() -> None:
    g = SquareGrid.from_map(cross_map(), cell_m=0.75)
    assert g.nx == math.ceil(20 / 0.75) and g.ny == g.nx
    assert g.free_fraction.sum() * 0.75**2 == pytest.approx(144.0)
    with pytest.raises(GridError):
        SquareGrid.from_map(cross_map(), cell_m=-1.0)


def test_flat_unflat_centre_polygon_neighbours() -> None:
    g = SquareGrid.from_map(cross_map(), cell_m=1.0)
    c = int(g.flat(3, 7))
    assert c == 7 * 20 + 3
    assert tuple(int(v) for v in g.unflat(c)) == (3, 7)
    assert np.allclose(g.center(c), (3.5, 7.5))
    assert g.polygon(c).bounds == (3.0, 7.0, 4.0, 8.0)
    assert int(g.flat(-1, 0)) == -1 and int(g.flat(0, 20)) == -1
    assert list(g.flat_index([0.5, 25.0], [0.5, 0.5])) == [0, -1]
    nb = g.neighbours(c, 1)
    assert len(nb) == 9 and c in nb
    corner = g.neighbours(0, 2)
    assert len(corner) == 9  # clipped at the grid edge


def test_json_round_trip() -> None:
    g = SquareGrid.from_map(cross_map(), cell_m=1.0, min_free_fraction=0.2)
    g2 = grid_from_json(g.to_json(), g.free_fraction)
    assert g2.to_json() == g.to_json()
    assert np.array_equal(g2.valid, g.valid)
    with pytest.raises(GridError):
        grid_from_json({**g.to_json(), "kind": "hexagon"}, g.free_fraction)


@settings(max_examples=60, deadline=None)
@given(
    x=st.floats(-5, 25, allow_nan=False),
    y=st.floats(-5, 25, allow_nan=False),
    cell=st.sampled_from([0.5, 1.0, 1.3]),
)
def test_cell_index_agrees_with_grid(x: float, y: float, cell: float) -> None:
    g = SquareGrid(0.0, 0.0, cell, 4, 4, np.ones((4, 4)))
    ix, iy = g.index(x, y)
    assert (int(ix), int(iy)) == cell_index(x, y, g.origin_x, g.origin_y, g.cell_m)
    if 0 <= ix < 4 and 0 <= iy < 4:
        assert g.polygon(int(g.flat(ix, iy))).covers(shapely.Point(x, y))
