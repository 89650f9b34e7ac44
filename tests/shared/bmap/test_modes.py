"""Clustering window records into behaviour modes (shared/bmap/modes.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared.behaviour.windows import CLASSES
from shared.bmap.modes import cluster_modes
from shared.bmap.records import WindowRecords


def _records(cells: list[int], classes: list[int], thetas: list[float]) -> WindowRecords:
    n = len(cells)
    z = np.column_stack([np.asarray(thetas), np.arange(n), np.zeros(n), np.zeros(n), np.ones(n)]).astype(np.float32)
    return WindowRecords(np.asarray(cells, np.int64), np.asarray(thetas, float), np.full(n, 0.01),
                         np.asarray(classes, np.int64), np.full(n, 0.9, np.float32), z)


def test_cluster_modes_per_cell_and_class() -> None:
    rng = np.random.default_rng(1)
    S, L = CLASSES.index("straight"), CLASSES.index("left")
    th = list(rng.normal(0.0, 0.05, 60)) + list(rng.normal(math.pi, 0.05, 30)) + list(rng.normal(1.2, 0.05, 10))
    cls = [S] * 90 + [L] * 10
    th += [0.5, 0.5]  # two stray windows in cell 3: below min_windows, dropped
    cls += [S, S]
    cells = [0] * 100 + [3, 3]
    rec = _records(cells, cls, th)
    t = cluster_modes(rec, 4, merge_rad=0.6, min_windows=3, min_fraction=0.02)
    assert list(t["mode_cell"]) == [0, 0, 0]
    assert list(t["mode_count"]) == [60, 30, 10]  # sorted by prior
    assert np.allclose(t["mode_prior"], [0.6, 0.3, 0.1])
    assert list(t["mode_class"]) == [S, S, L]
    assert abs(t["mode_theta"][0]) < 0.05 and abs(abs(t["mode_theta"][1]) - math.pi) < 0.05
    assert t["mode_theta"][2] == pytest.approx(1.2, abs=0.05)
    assert np.all(t["mode_spread"] < 0.1)
    # z centroid = mean latent of the members (first latent component is θ here)
    assert t["mode_z"][0, 0] == pytest.approx(float(np.mean(th[:60])), abs=1e-5)
    assert t["mode_z"].shape == (3, 5)
