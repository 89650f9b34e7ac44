"""Reachable cells and aimed-round targets (shared/bmap/coverage.py)."""

from __future__ import annotations

import numpy as np

from shared.bmap.coverage import aimed_pairs, reachability, reachable_fraction, thin_targets
from shared.bmap.grid import SquareGrid
from shared.maps.model import FloorMap
from shared.planning.paths import get_prm
from tests.factories import sq


def test_reachability_of_an_open_room_and_points_inside_each_cell() -> None:
    fmap = FloorMap("room", sq(0, 0, 8, 3))
    grid = SquareGrid.from_map(fmap)
    prm = get_prm(fmap)
    reach = reachability(grid, prm, min_fraction=0.2, seed=0)
    assert reach.reachable.sum() == grid.valid.sum() == 24
    assert np.all((reach.fraction > 0) & (reach.fraction <= 1.0))
    for cell, pts in reach.points.items():  # known-good points lie in their own cell and in free space
        assert np.array_equal(grid.flat_index(pts[:, 0], pts[:, 1]), np.full(len(pts), cell))
        assert fmap.contains(pts[:, 0], pts[:, 1]).all()
    assert np.array_equal(reachable_fraction(fmap, grid, prm), reachability(grid, prm, min_fraction=0.0).fraction)
    # a higher threshold drops the cells along the walls (only part of them clears the roadmap clearance)
    strict = reachability(grid, prm, min_fraction=0.9, seed=0)
    assert 0 < strict.reachable.sum() < reach.reachable.sum()


def test_thin_targets_keeps_no_two_neighbours_and_prefers_priority() -> None:
    grid = SquareGrid(0.0, 0.0, 1.0, 6, 4, np.ones((4, 6)))
    cells = np.arange(grid.n_cells)
    priority = np.zeros(grid.n_cells)
    priority[int(grid.flat(3, 2))] = 5.0
    keep = thin_targets(grid, cells, priority)
    kept = cells[keep]
    assert int(grid.flat(3, 2)) in kept
    ix, iy = grid.unflat(kept)
    for a in range(len(kept)):
        for b in range(a + 1, len(kept)):
            assert max(abs(int(ix[a]) - int(ix[b])), abs(int(iy[a]) - int(iy[b]))) >= 2
    assert len(kept) >= 4  # greedy, not empty: a 6 x 4 grid has room for at least 4 separate cells


def test_aimed_pairs_end_in_their_target_cell_and_start_nearby() -> None:
    fmap = FloorMap("room", sq(0, 0, 8, 3))
    grid = SquareGrid.from_map(fmap)
    reach = reachability(grid, get_prm(fmap), min_fraction=0.2, seed=0)
    target = np.array([int(grid.flat(6, 1))])
    pairs, owner = aimed_pairs(grid, reach, target, np.array([5]), np.random.default_rng(0), near_m=(1.5, 5.0))
    assert pairs.shape == (5, 4) and (owner == target[0]).all()
    assert (grid.flat_index(pairs[:, 2], pairs[:, 3]) == target[0]).all()  # goals inside the target cell
    start_cells = grid.flat_index(pairs[:, 0], pairs[:, 1])
    centre = grid.center(target[0])
    d = np.hypot(*(grid.center(start_cells) - centre).T)
    assert ((d >= 1.5) & (d <= 5.0)).all()
