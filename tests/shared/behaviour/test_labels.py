"""Label protocols on hand-made straight / left / right arcs."""

from __future__ import annotations

import numpy as np
import pytest

from shared.behaviour.dataset import arc_path, clothoid_path, straight_path
from shared.behaviour.labels import (
    AMBIGUOUS,
    LEFT,
    RIGHT,
    STRAIGHT,
    LabelError,
    class_counts,
    geometric_labels,
    heading_change,
    labels_from_heading_change,
    paper_labels,
    window_labels,
)
from shared.behaviour.windows import sliding_windows


def _windows(p, n=12):
    return sliding_windows(p.x, p.y, p.theta, p.kappa, n=n)


@pytest.mark.parametrize("theta0", [0.0, 1.0, -2.5, 3.1])
def test_geometric_straight_left_right(theta0: float) -> None:
    for p, want in (
        (straight_path(5.0, theta0=theta0), STRAIGHT),
        (arc_path(5.0, 0.5, theta0=theta0), LEFT),
        (arc_path(5.0, -0.5, theta0=theta0), RIGHT),
    ):
        lab = geometric_labels(_windows(p), 0.12, 0.06)
        assert len(lab) == len(p) - 11
        assert np.all(lab == want)


def test_heading_change_matches_curvature() -> None:
    p = arc_path(4.0, 0.3)
    d = heading_change(_windows(p))
    np.testing.assert_allclose(d, 0.3 * 1.1, atol=1e-5)  # κ · (n − 1) δs


def test_thresholds_and_ambiguous_band() -> None:
    lab = labels_from_heading_change(np.array([0.2, 0.12, 0.1, 0.06, 0.0, -0.08, -0.12, -1.0]), 0.12, 0.06)
    assert lab.tolist() == [LEFT, LEFT, AMBIGUOUS, STRAIGHT, STRAIGHT, AMBIGUOUS, RIGHT, RIGHT]
    with pytest.raises(LabelError):
        labels_from_heading_change(np.zeros(2), 0.05, 0.1)


def test_gentle_arc_is_ambiguous_and_clothoid_mixes() -> None:
    # κ = 0.08 → Δθ = 0.088 over a window: between the thresholds
    assert np.all(geometric_labels(_windows(arc_path(3.0, 0.08)), 0.12, 0.06) == AMBIGUOUS)
    p = clothoid_path([(3.0, 0.0, 0.0), (2.0, 0.0, 0.6), (2.0, 0.6, 0.6), (3.0, 0.0, 0.0)])
    c = class_counts(geometric_labels(_windows(p), 0.12, 0.06))
    assert c["straight"] > 0 and c["left"] > 0 and c["right"] == 0


def test_paper_protocol_inherits_path_class() -> None:
    p = clothoid_path([(3.0, 0.0, 0.0), (2.0, 0.0, -0.6), (3.0, 0.0, 0.0)])
    w = _windows(p)
    lab = window_labels(w, "paper", path_label=RIGHT)
    assert np.all(lab == RIGHT) and len(lab) == len(w)
    geo = window_labels(w, "geometric", turn_threshold=0.12, straight_threshold=0.06)
    assert np.any(geo == STRAIGHT)  # the straight approach is "right" only under the paper protocol
    with pytest.raises(LabelError):
        paper_labels(-1, 3)
    with pytest.raises(LabelError):
        window_labels(w, "bogus")


def test_defaults_come_from_settings() -> None:
    lab = geometric_labels(_windows(arc_path(3.0, 0.5)))
    assert np.all(lab == LEFT)
