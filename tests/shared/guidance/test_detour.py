"""Reactive detours (shared.guidance.detour): clear of the obstacle and of the walls, back on the route, the
side behind a crossing person, kept while safe, dropped when the obstacle is gone, and a reason when none is safe."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared.guidance.detour import DetourParams, ObstacleTrack, WallCheck, plan_detour
from shared.guidance.mission_geometry import MissionGeometry
from tests.factories import corridor_map, corridor_mission_on

P = DetourParams()


def geometry(y0: float = 0.0, y1: float = 5.0, walls: bool = True) -> MissionGeometry:
    fmap = corridor_map(y0, y1)
    return MissionGeometry(corridor_mission_on(fmap), WallCheck(fmap) if walls else None, P)


def plan(geo: MissionGeometry, x: float, obstacles: list[ObstacleTrack], v: float = 0.6, current=None, y: float = 2.5):  # noqa: ANN001, ANN201
    s, _ = geo.project(x, y)
    return plan_detour(geo.route, s_walker=s, x=x, y=y, v=v, obstacles=obstacles, params=P, walls=geo.walls, current=current)


def footprint(d) -> tuple[np.ndarray, np.ndarray]:  # noqa: ANN001
    return d.x + P.body_offset * np.cos(d.theta), d.y + P.body_offset * np.sin(d.theta)


def test_a_static_obstacle_on_the_route_gets_a_detour_clear_of_it_and_of_the_walls() -> None:
    geo = geometry()
    ob = ObstacleTrack("p1", 9.0, 2.5, radius=0.3)
    p = plan(geo, 5.0, [ob])
    assert p.status == "detour" and p.conflicts == ("p1",) and p.detour is not None
    d = p.detour
    bx, by = footprint(d)
    gap = np.hypot(bx - ob.x, by - ob.y) - ob.radius - P.body_radius
    assert gap.min() >= P.margin - 1e-9
    wall = np.minimum(by - 0.0, 5.0 - by) - P.body_radius
    assert wall.min() >= P.wall_margin - 1e-6
    assert np.abs(d.kappa).max() <= P.max_kappa
    # it leaves the route and comes back to it, tangent to it, within a few metres after the obstacle
    assert abs(d.y[0] - 2.5) < 1e-6 and abs(d.y[-1] - 2.5) < 1e-6 and abs(math.remainder(d.theta[-1], 2 * math.pi)) < 1e-6
    assert d.x[0] >= 5.0 - 1e-9 and d.x[-1] - ob.x <= 3.5
    assert np.abs(d.y - 2.5).max() > ob.radius + P.body_radius + P.margin


def test_no_room_between_the_obstacle_and_the_walls_is_no_safe_detour_and_says_why() -> None:
    geo = geometry(1.3, 3.7)  # 2.4 m wide: no way past a person standing in the middle with 0.5 m to spare
    p = plan(geo, 5.0, [ObstacleTrack("p1", 9.0, 2.5, radius=0.3)])
    assert p.status == "blocked" and p.detour is None and p.conflicts == ("p1",)
    assert p.reason.startswith("no safe detour around p1") and "walls" in p.reason


def test_without_the_missions_map_no_detour_is_known_to_be_safe() -> None:
    p = plan(geometry(walls=False), 5.0, [ObstacleTrack("p1", 9.0, 2.5, radius=0.3)])
    assert p.status == "blocked" and "no map" in p.reason


@pytest.mark.parametrize("ob", [ObstacleTrack("beside", 9.0, 4.4, radius=0.3), ObstacleTrack("far", 15.0, 2.5, radius=0.3),
                                ObstacleTrack("behind", 3.0, 2.5, radius=0.3), ObstacleTrack("gone-by", 9.0, 3.2, vy=1.2)])
def test_obstacles_out_of_the_way_need_no_detour(ob: ObstacleTrack) -> None:
    # beside the route beyond the margin, beyond the horizon, behind the walker, or crossing well before it arrives
    p = plan(geometry(), 5.0, [ob])
    assert p.status == "clear" and p.detour is None


def test_a_person_crossing_the_route_is_passed_behind_and_clear_at_every_moment() -> None:
    geo = geometry(-5.0, 10.0)  # a hall
    ob = ObstacleTrack("c1", 8.0, -3.0, vx=0.0, vy=1.2, radius=0.25)  # from the right, reaches the route in 4.6 s
    p = plan(geo, 4.0, [ob])
    assert p.status == "detour" and p.detour is not None
    d = p.detour
    assert d.side == -1 and (d.y - 2.5).min() < -0.5  # behind: on the side it comes from
    # the walker on the detour at the speed of the prediction, any time in the band: never within the margin
    bx, by = footprint(d)
    s_walker, _ = geo.project(4.0, 2.5)
    for late in np.linspace(-P.early_s, P.late_s, 5):
        t = (d.s_in - s_walker + d.s) / 0.6 + late
        gap = np.hypot(bx - ob.x - ob.vx * t, by - ob.y - ob.vy * t) - ob.radius - P.body_radius
        assert gap.min() >= P.margin - 1e-6


def test_the_detour_in_force_is_kept_while_safe_and_dropped_when_its_obstacle_is_gone() -> None:
    geo = geometry()
    ob = ObstacleTrack("p1", 9.0, 2.5, radius=0.3)
    first = geo.plan_detour(5.0, 2.5, 0.6, [ob])
    assert first.status == "detour" and "p1" in geo.detours
    d = first.detour
    assert d is not None
    j = len(d.x) // 3  # the walker part-way along it
    again = geo.plan_detour(float(d.x[j]), float(d.y[j]), 0.6, [ob])
    assert again.status == "detour" and again.detour is d  # the same detour: no jump of the reference
    ref = geo.reference(float(d.x[j]), float(d.y[j]), 0.0)
    assert ref.source == "detour" and ref.theta == pytest.approx(math.remainder(float(d.theta[j]), 2 * math.pi))
    assert geo.reference(float(d.x[j]), float(d.y[j]), 0.0, detour=False).source != "detour"  # the behavioural map's
    gone = geo.plan_detour(float(d.x[j]), float(d.y[j]), 0.6, [])
    assert gone.status == "clear" and not geo.detours


def test_an_obstacle_stays_in_the_way_until_it_clears_by_the_hysteresis() -> None:
    geo = geometry()
    # beside the route: a gap just under the margin, then just over it (but under margin + hysteresis)
    near = ObstacleTrack("p1", 9.0, 2.5 + 0.3 + P.body_radius + P.margin - 0.05, radius=0.3)
    assert geo.plan_detour(5.0, 2.5, 0.6, [near]).conflicts == ("p1",)
    just_out = ObstacleTrack("p1", 9.0, near.y + 0.1, radius=0.3)
    assert geo.plan_detour(5.0, 2.5, 0.6, [just_out]).conflicts == ("p1",)  # sticky
    assert plan(geometry(), 5.0, [just_out]).status == "clear"  # a fresh look: out of the way
