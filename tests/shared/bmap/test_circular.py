"""Circular statistics (shared/bmap/circular.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared.bmap.circular import angle_diff, circular_mean, circular_modes, circular_spread


def test_circular_mean_wraps_and_spread() -> None:
    m, r = circular_mean(np.array([math.pi - 0.1, -math.pi + 0.1]))
    assert abs(abs(m) - math.pi) < 1e-9 and r == pytest.approx(math.cos(0.1))
    m, r = circular_mean(np.array([0.0, math.pi / 2]))
    assert m == pytest.approx(math.pi / 4)
    assert circular_spread(1.0) == 0.0
    assert circular_spread(math.exp(-0.5 * 0.2**2)) == pytest.approx(0.2)
    assert angle_diff(3.1, -3.1) == pytest.approx(2 * math.pi - 6.2)


def test_circular_modes_separates_opposite_directions_and_merges_close_ones() -> None:
    rng = np.random.default_rng(0)
    t = np.concatenate([rng.normal(0.0, 0.05, 50), rng.normal(math.pi, 0.05, 30)])
    lab = circular_modes(t, merge_rad=0.6)
    assert len(set(lab.tolist())) == 2
    assert len(set(lab[:50].tolist())) == 1 and len(set(lab[50:].tolist())) == 1
    # two bumps 0.3 rad apart are one mode at merge 0.6, two at merge 0.2
    t2 = np.concatenate([rng.normal(0.0, 0.02, 40), rng.normal(0.3, 0.02, 40)])
    assert len(set(circular_modes(t2, merge_rad=0.6).tolist())) == 1
    assert len(set(circular_modes(t2, merge_rad=0.2).tolist())) == 2
    # one cluster across the ±π seam stays one mode
    t3 = np.concatenate([rng.normal(math.pi - 0.05, 0.02, 20), rng.normal(-math.pi + 0.05, 0.02, 20)])
    assert len(set(circular_modes(t3, merge_rad=0.6).tolist())) == 1
