"""Mission geometry: the per-cell reference of a mission — the cell's own, and beyond the route's
neighbourhood a way back to the route."""

import math

import pytest

from shared.guidance.mission_geometry import MissionGeometry
from shared.guidance.missions import straight_mission


@pytest.fixture
def geo():
    return MissionGeometry(straight_mission(0.0, 0.5, 10.0, 0.5, mission_id="m", goal_tolerance_m=0.5))


def test_a_route_cell_gives_its_own_reference(geo):
    ref = geo.reference(5.2, 0.6, 0.0)
    assert (ref.source, ref.cls, ref.ix, ref.iy) == ("cell", "straight", 5, 0) and ref.theta == pytest.approx(0.0)


def test_beyond_the_neighbourhood_the_reference_leads_back_to_the_route_at_45_degrees(geo):
    ref = geo.reference(4.0, 3.5, 0.0)  # 3 m left of the route
    assert ref.source == "rejoin" and ref.cls == "straight" and ref.kappa == 0.0
    assert ref.theta == pytest.approx(-math.pi / 4, abs=0.02) and ref.deviation == pytest.approx(3.0, abs=0.02)
    assert ref.modes == (("straight", pytest.approx(ref.theta)),)  # walking that way back is accepted
    # right of it, and the branch nearest the walker's heading
    assert geo.reference(4.0, -2.5, 2 * math.pi).theta == pytest.approx(2 * math.pi + math.pi / 4, abs=0.02)


def test_past_the_end_of_the_route_the_way_back_is_towards_the_goal(geo):
    ref = geo.reference(12.0, 3.5, 0.0)
    assert ref.source == "rejoin" and ref.theta == pytest.approx(math.atan2(0.5 - 3.5, 10.0 - 12.0), abs=0.02)


def test_a_mission_without_cell_references_keeps_the_route_geometry():
    m = straight_mission(0.0, 0.5, 10.0, 0.5, mission_id="m", goal_tolerance_m=0.5).model_copy(update={"cells": []})
    assert MissionGeometry(m).reference(4.0, 3.5, 0.0).source == "route"


def test_nearest_is_the_closest_route_sample_and_its_distance():
    """The scan gives what a k-d tree over the same samples gives, sample and distance, on a curved route."""
    import numpy as np
    from scipy.spatial import cKDTree

    xs = np.linspace(0.0, 12.0, 121)
    ys = 2.0 * np.sin(xs / 3.0)
    m = straight_mission(0.0, 0.0, 12.0, 0.0, mission_id="c", goal_tolerance_m=0.5)
    geo = MissionGeometry(m.model_copy(update={"route_x_m": xs.tolist(), "route_y_m": ys.tolist(),
                                               "route_theta_rad": [], "route_kappa_1pm": []}))  # fmt: skip
    tree = cKDTree(np.column_stack([xs, ys]))
    rng = np.random.default_rng(0)
    for x, y in rng.uniform([-2.0, -4.0], [14.0, 4.0], size=(500, 2)):
        d, i = tree.query((x, y))
        assert geo.nearest(float(x), float(y)) == (int(i), pytest.approx(float(d), abs=1e-12))
    assert geo.nearest(5.0, 2.0 * math.sin(5.0 / 3.0)) == (50, 0.0)  # on a sample
