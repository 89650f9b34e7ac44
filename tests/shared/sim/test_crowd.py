"""The world's other people (shared.sim.crowd): scripted crossings from wall to wall, real tracks replayed across the
person's path, roles; the simulated person makes room for them (shared.sim.people) and contacts are counted."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared.guidance.detour import WallCheck
from shared.planning.sampling import SampledPath
from shared.settings import PedestrianSpec, SimScenario, load_settings
from shared.sim.crowd import CrowdError, build_crowd, dataset_tracks, role_of
from shared.sim.scenario import DEMO_SCENARIOS, SimWorld, run_offline, scenario_pedestrians
from tests.factories import KIT_PEDESTRIANS, corridor_map, straight_path

needs_tracks = pytest.mark.skipif(not (KIT_PEDESTRIANS / "thor3").is_dir(), reason="../shared/data/pedestrians not present")
PATH: SampledPath = straight_path(1.0, 2.5, 0.0, 18.0)


def test_a_scripted_person_crosses_the_path_wall_to_wall_passing_the_point_at_its_time() -> None:
    fmap = corridor_map()
    spec = PedestrianSpec(route_s_m=6.0, t_s=4.0, side="right", speed_mps=1.0, radius_m=0.25)
    (p,) = build_crowd([spec], fmap, PATH).pedestrians
    assert p.id == "p1" and p.role == "crossing" and p.heading == pytest.approx(math.pi / 2)
    at = p.state(4.0)
    assert at is not None and (at.x, at.y, at.vx, at.vy) == pytest.approx((7.0, 2.5, 0.0, 1.0))
    assert p.state(p.t0 - 0.01) is None and p.state(p.t1 + 0.01) is None  # only while it walks
    walls = WallCheck(fmap)
    ends = p.path()
    assert np.all(walls.clearance(ends[:, 0], ends[:, 1]) >= 0.25) and ends[0, 1] < 0.5 and ends[1, 1] > 4.5


def test_roles_follow_the_direction_of_the_walk() -> None:
    assert role_of(0.1, 0.0) == "along" and role_of(1.5, 0.0) == "crossing" and role_of(-3.0, 0.0) == "oncoming"
    fmap = corridor_map()
    (p,) = build_crowd([PedestrianSpec(route_s_m=6.0, heading_rad=math.pi, length_m=4.0, lateral_m=1.0)], fmap, PATH).pedestrians
    assert p.role == "oncoming" and p.state(p.t0 + 0.1).y == pytest.approx(3.5)  # type: ignore[union-attr]


def test_a_person_who_cannot_be_placed_is_a_clear_error() -> None:
    with pytest.raises(CrowdError, match="not free"):
        build_crowd([PedestrianSpec(at=[5.0, 4.9])], corridor_map(), PATH)
    with pytest.raises(CrowdError, match="repeat"):
        build_crowd([PedestrianSpec(id="a", route_s_m=3.0), PedestrianSpec(id="a", route_s_m=5.0)], corridor_map(), PATH)
    with pytest.raises(CrowdError, match="no such file"):
        dataset_tracks("/nonexistent/tracks.csv")


@needs_tracks
@pytest.mark.parametrize("dataset", ["thor3", "eth_ucy/students003"])
def test_a_real_track_is_replayed_across_the_path_inside_the_free_space(dataset: str) -> None:
    from shared.maps.model import FloorMap
    from tests.factories import sq

    hall = FloorMap("hall", sq(0, -8, 20, 12))
    spec = PedestrianSpec(kind="recorded", dataset=dataset, route_s_m=8.0, t_s=5.0, side="left")
    (p,) = build_crowd([spec], hall, PATH, seed=3).pedestrians
    assert p.kind == "recorded" and p.source.startswith(dataset + "#") and p.role == "crossing"
    mid = p.state(5.0)
    assert mid is not None and math.hypot(mid.x - 9.0, mid.y - 2.5) < 1e-6  # its mid-walk on the crossing point
    assert 0.3 < math.hypot(mid.vx, mid.vy) < 2.5 and mid.vy < 0  # from the left: walking to the right (−y)
    walls = WallCheck(hall)
    assert np.all(walls.clearance(p.x, p.y) >= 0.25)
    steps = np.hypot(np.diff(p.x), np.diff(p.y))
    assert np.allclose(np.diff(p.t), 0.4, atol=0.02) and steps.max() < 1.5  # the real 2.5 Hz samples, rigidly moved
    other = build_crowd([spec], hall, PATH, seed=4).pedestrians[0]
    assert other.source != p.source or np.allclose(other.x, p.x)  # the seed picks the person


@pytest.mark.parametrize("name", ["crossing", "crowd"])
def test_the_demo_scenarios_are_placeable_for_a_population(name: str) -> None:
    if name == "crowd" and not (KIT_PEDESTRIANS / "thor3").is_dir():
        pytest.skip("../shared/data/pedestrians not present")
    s = load_settings()
    for m in ("cross", "povo2Atrium"):
        for k in (0, 1, 7):
            sc = SimScenario(map=m, profile="diligent", **DEMO_SCENARIOS[m], seed=k, pedestrians=scenario_pedestrians(name, m, k))
            w = SimWorld(s, sc)
            assert len(w.crowd) == (1 if name == "crossing" else 3) and w.crowd.pedestrians[0].role == "crossing"


def test_the_person_slows_and_steps_aside_for_someone_crossing_in_front_and_contacts_are_counted() -> None:
    s = load_settings()
    base = {**DEMO_SCENARIOS["cross"], "map": "cross", "profile": "diligent"}
    ped = PedestrianSpec(route_s_m=5.0, heading_rad=math.pi / 2, t_s=8.5, length_m=10.0)
    alone = run_offline(SimWorld(s, SimScenario(**base)), 30.0)
    met = run_offline(SimWorld(s, SimScenario(**base, pedestrians=[ped])), 30.0)
    assert met.goal_reached and alone.goal_reached and met.world.goal_reached_t > alone.world.goal_reached_t + 0.5
    w = SimWorld(s, SimScenario(**base, pedestrians=[ped]))
    gaps, speeds = [], []
    while w.t < 12.0:
        w.step(0.01, 0.0, 0.0)
        gaps += [g for _i, g in w.pedestrian_gaps()]
        speeds.append(w.state.v)
    assert min(gaps) > 0.3 and w.pedestrian_contacts == 0 and min(speeds[600:1000]) < 0.4
    # somebody who does not make room walks into them: the contact is an event, counted once
    w = SimWorld(s, SimScenario(**base, pedestrians=[ped]))
    w.person.pedestrians = None
    events = []
    while w.t < 12.0:
        events += [e for e in w.step(0.01, 0.0, 0.0).events if e[0] == "pedestrian"]
    assert w.pedestrian_contacts == len(events) == 1 and "pedestrian p1" in events[0][1]
