"""Mission builders (shared/guidance/missions.py): straight-mission geometry, the route mission the API sends
(on the bundled cross map with its shipped behavioural map, models/bmaps/cross.npz), the route-only fallback."""

from __future__ import annotations

import math

import pytest

from shared.bmap.artefact import BehaviouralMap, default_bmap_path
from shared.bmap.route_reference import route_reference
from shared.guidance.missions import bench_mission, route_mission, route_only_mission, route_plan, straight_mission
from shared.maps.loading import load_map
from shared.settings import get_settings

START, GOAL = (4.0, 10.0), (10.0, 16.0)  # the cross demo: west arm → north arm


@pytest.fixture(scope="module")
def cross():
    fmap = load_map("cross")
    return fmap, BehaviouralMap.load(default_bmap_path("cross"), fmap=fmap)


def dump(m):
    return m.model_dump(exclude={"stamp_s"})


def test_straight_mission_geometry():
    m = straight_mission(2.0, 10.0, 18.0, 10.0, mission_id="s", robot_id="walker2")
    assert (m.mission_id, m.robot_id, m.map_hash) == ("s", "walker2", "")
    assert (m.goal_x_m, m.goal_y_m) == (18.0, 10.0)
    assert (m.route_x_m[0], m.route_y_m[0], m.route_x_m[-1], m.route_y_m[-1]) == (2.0, 10.0, 18.0, 10.0)
    pairs = zip(m.route_x_m, m.route_x_m[1:], m.route_y_m, m.route_y_m[1:], strict=False)
    steps = [math.hypot(b - a, d - c) for a, b, c, d in pairs]
    assert len(m.route_x_m) == 80 and max(steps) - min(steps) < 1e-9 and 0.2 <= steps[0] < 0.21
    assert set(m.route_theta_rad) == {0.0} and set(m.route_kappa_1pm) == {0.0}
    # one straight reference along the heading in every 1 m cell the route crosses
    assert sorted((c.ix, c.iy) for c in m.cells) == [(ix, 10) for ix in range(2, 19)]
    assert {(c.cls, c.theta_rad, c.support) for c in m.cells} == {("straight", 0.0, 1.0)}
    assert m.goal_tolerance_m == get_settings().controller.goal_tolerance_m == 0.5


def test_straight_mission_diagonal_heading_and_tolerance():
    m = straight_mission(0.0, 0.0, 3.0, 3.0, mission_id="d", goal_tolerance_m=0.25)
    th = math.pi / 4
    assert all(abs(t - th) < 1e-12 for t in m.route_theta_rad) and {c.theta_rad for c in m.cells} == {th}
    assert {(c.ix, c.iy) for c in m.cells} >= {(0, 0), (1, 1), (2, 2), (3, 3)}
    assert m.robot_id == "walker1" and m.goal_tolerance_m == 0.25


def test_route_mission_is_the_route_reference_as_a_mission(cross):
    fmap, bmap = cross
    m = route_mission(fmap, bmap, START, GOAL, mission_id="r", robot_id="walker1")
    rr = route_reference(bmap, fmap, START, GOAL)
    assert dump(m) == dump(rr.to_mission("r", "walker1"))  # the goal tolerance is the Mission's default, 0.5
    assert m.cells and m.bmap_id == bmap.bmap_id and m.map_hash == fmap.content_hash()
    plan = route_plan(fmap, bmap, START, GOAL, mission_id="r", robot_id="walker1")
    assert dump(plan.mission) == dump(m) and plan.reference.to_geojson() == rr.to_geojson()
    named = route_mission(fmap, bmap, START, "north", mission_id="n", robot_id="walker3", goal_tolerance_m=0.3)
    north = fmap.place("north")
    assert (named.goal_x_m, named.goal_y_m) == (north.x, north.y) and named.robot_id == "walker3"
    assert named.goal_tolerance_m == 0.3


def test_bench_mission_is_the_route_mission_on_the_shipped_bmap(cross):
    fmap, bmap = cross
    m, reason = bench_mission(fmap, START, GOAL, mission_id="b", robot_id="walker1", theta0=0.0)
    assert reason is None
    assert dump(m) == dump(route_mission(fmap, bmap, START, GOAL, mission_id="b", robot_id="walker1", theta0=0.0))


def test_bench_mission_falls_back_to_the_route_alone_and_says_why(cross, tmp_path):
    fmap, _ = cross
    m, reason = bench_mission(fmap, START, GOAL, mission_id="f", robot_id="walker1", bmap_path=tmp_path / "none.npz")
    assert reason is not None and reason.startswith("BehaviouralMapError") and "does not exist" in reason
    assert dump(m) == dump(route_only_mission(fmap, START, GOAL, mission_id="f", robot_id="walker1"))
    assert m.cells == [] and m.map_hash == fmap.content_hash() and (m.goal_x_m, m.goal_y_m) == GOAL
    assert math.hypot(m.route_x_m[0] - START[0], m.route_y_m[0] - START[1]) < 1e-6
    assert math.hypot(m.route_x_m[-1] - GOAL[0], m.route_y_m[-1] - GOAL[1]) < 0.1  # the last sample of the path
    assert len(m.route_theta_rad) == len(m.route_kappa_1pm) == len(m.route_x_m)
    assert m.danger_zones == [[list(p) for p in d.ring] for d in fmap.danger_zones]
    assert m.goal_tolerance_m == get_settings().controller.goal_tolerance_m
