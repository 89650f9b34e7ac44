"""shared/planning/plan.py: the roadmap cache and one path on it."""

from __future__ import annotations

import numpy as np
import pytest

from shared.planning.plan import PathError, get_prm, plan_path, roadmap_params
from tests.shared.planning.test_prm import cross_map


def test_one_roadmap_per_map_and_parameters_and_a_path_on_it() -> None:
    fmap = cross_map()
    prm = get_prm(fmap, 3)
    assert get_prm(fmap, 3) is prm and get_prm(fmap, 4) is not prm
    assert roadmap_params({"k": 7, "density": None})["k"] == 7
    path = plan_path(prm, (10, 1), (1, 10))
    assert np.hypot(path.x[0] - 10, path.y[0] - 1) < 1e-6 and np.hypot(path.x[-1] - 1, path.y[-1] - 10) <= 0.1  # (every 0.1 m)
    assert bool(fmap.contains(path.x, path.y).all())


def test_no_path_says_why() -> None:
    with pytest.raises(PathError, match="inside a wall"):
        plan_path(cross_map(), (4, 4), (10, 10))
