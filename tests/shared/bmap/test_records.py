"""Windows → cells (shared/bmap/records.py)."""

from __future__ import annotations

import math

import numpy as np

from shared.bmap.grid import SquareGrid
from shared.bmap.records import path_windows_in_cells
from shared.planning.sampling import SampledPath
from tests.factories import straight_path as straight


def test_path_windows_in_cells_uses_last_sample_cell_and_in_cell_headings() -> None:
    g = SquareGrid(0.0, 0.0, 1.0, 8, 2, np.ones((2, 8)))
    p = straight(0.05, 0.5, 0.0, 3.0)
    w, cell, theta, kappa = path_windows_in_cells(p, g, 12)
    assert w.shape == (len(p) - 11, 5, 12)
    ends = np.arange(11, len(p))
    assert np.array_equal(cell, g.flat_index(p.x[ends], p.y[ends]))
    assert np.allclose(theta, 0.0) and np.allclose(kappa, 0.0)
    # heading +x until x = 1, then +y: windows ending in the second cell only see its samples
    s = np.arange(0, 2.0, 0.1)
    x = np.where(s < 0.95, 0.05 + s, 0.95 + 0.05)
    y = np.where(s < 0.95, 0.5, 0.5 + (s - 0.95))
    th = np.where(s < 0.95, 0.0, math.pi / 2)
    bent = SampledPath(s, x + 0.5 * (s >= 0.95), y, th, np.zeros_like(s))
    w, cell, theta, _ = path_windows_in_cells(bent, g, 12)
    in_second = cell == int(g.flat(1, 0))
    assert in_second.any()
    assert np.allclose(theta[in_second], math.pi / 2)
