"""Simulated people on the cross map: each profile behaves as named (walker + person model, no bus)."""

import math
from dataclasses import dataclass

import numpy as np
import pytest

from shared.bus.messages import Mission, Pose, WheelState
from shared.guidance.guidance import Guidance, GuidanceInputs
from shared.planning.paths import plan_path
from shared.settings import load_settings
from shared.sim.people import Person
from shared.sim.profiles import Profile, ProfileError, get_profile, load_profiles
from shared.sim.scenario import DEMO_SCENARIOS, make_world, resolve_point, run_offline
from shared.sim.walker_model import WalkerState
from tests.factories import KIT

CROSS = DEMO_SCENARIOS["cross"]
GOAL = tuple(CROSS["goal"])
WRONG = tuple(CROSS["wrong_goal"])


def route_distance(x, y, route):
    pts = np.column_stack([route.x, route.y])
    return np.array([np.hypot(*(pts - (a, b)).T).min() for a, b in zip(x, y, strict=True)])


@pytest.fixture(scope="module")
def route():
    from shared.maps.loading import load_map

    return plan_path(load_map("cross"), CROSS["start"][:2], GOAL, theta0=CROSS["start"][2])


@pytest.fixture(scope="module")
def unguided():
    return {p: run_offline(make_world(p, "cross"), 45.0) for p in ("diligent", "alternative", "rough", "deviating", "forcing")}


def test_bundled_profiles_and_user_overrides(tmp_path):
    profs = load_profiles(load_settings())
    assert {"diligent", "alternative", "rough", "deviating", "forcing"} <= set(profs)
    assert profs["forcing"].yielding == 0.0 and profs["forcing"].forcing > 0
    f = tmp_path / "people.json"
    f.write_text('{"profiles": {"hurried": {"intent": "route", "speed_mps": 0.9}, "diligent": {"yielding": 0.3}}}')
    s = load_settings(sim={"profiles_file": str(f), "profiles": {"slow": {"speed_mps": 0.3, "yielding": 1.0}}})
    profs = load_profiles(s)
    assert profs["hurried"].speed_mps == 0.9 and profs["slow"].yielding == 1.0
    assert profs["diligent"].yielding == 0.3 and profs["diligent"].intent == "route"  # merged, not replaced
    with pytest.raises(ProfileError, match="unknown parameter"):
        load_profiles(load_settings(sim={"profiles": {"bad": {"speeed": 1.0}}}))
    with pytest.raises(ProfileError, match="unknown person profile"):
        get_profile("nobody", load_settings())
    with pytest.raises(ProfileError, match="yielding"):
        Profile("x", yielding=1.5)


def test_diligent_follows_the_route_to_the_goal(unguided, route):
    tr = unguided["diligent"]
    assert tr.goal_reached and tr.world.collisions == 0
    assert route_distance(tr.x, tr.y, route).max() < 0.4


def test_alternative_walks_its_own_path_to_the_same_goal(unguided, route):
    tr = unguided["alternative"]
    assert tr.goal_reached and tr.world.collisions == 0
    own = tr.world.intended
    assert route_distance(own.x, own.y, route).max() > 0.3  # a different path …
    assert route_distance(tr.x, tr.y, route).max() > route_distance(unguided["diligent"].x, unguided["diligent"].y, route).max()


def test_each_alternative_person_walks_their_own_roadmap():
    from shared.maps.loading import load_map
    from shared.sim.intent import intended_path
    from shared.sim.profiles import get_profile

    fmap = load_map("cross")
    prof = get_profile("alternative")
    a, g = intended_path(prof, fmap, (4.0, 10.0), (10.0, 16.0), theta0=0.0)
    again, _ = intended_path(prof, fmap, (4.0, 10.0), (10.0, 16.0), theta0=0.0, person=0)
    other, g1 = intended_path(prof, fmap, (4.0, 10.0), (10.0, 16.0), theta0=0.0, person=1)
    assert g == g1 == (10.0, 16.0)
    assert np.array_equal(a.x, again.x)  # person 0 is the profile's own roadmap seed
    assert len(a.x) != len(other.x) or not np.allclose(a.x, other.x)


def test_rough_is_noisy_but_arrives(unguided, route):
    tr, dil = unguided["rough"], unguided["diligent"]
    assert tr.goal_reached and tr.world.collisions == 0
    wiggle = lambda t: np.abs(np.diff(np.unwrap(t.theta), 2)).sum()  # noqa: E731
    assert wiggle(tr) > 2 * wiggle(dil)


@pytest.mark.parametrize("profile", ["deviating", "forcing"])
def test_wrong_exit_profiles_take_the_wrong_exit_with_guidance_off(unguided, profile):
    tr = unguided[profile]
    assert not tr.goal_reached and tr.world.collisions == 0
    assert math.hypot(tr.x[-1] - WRONG[0], tr.y[-1] - WRONG[1]) < 0.6
    assert tr.world.person.arrived


def test_yielding_relaxes_and_forcing_pushes_harder():
    st = WalkerState(x=0, y=0, theta=0.0, alpha_l=0.3, alpha_r=0.3)  # wheels turned left of the straight path

    class P:  # straight path along +x
        x = np.linspace(0, 10, 101)
        y = np.zeros(101)

    def effort(profile, torque):
        p = Person(profile, P, (10.0, 0.0))
        p.v = 0.5
        return p.act(0.01, st, torque, torque).effort_l

    free = effort(Profile("a", yielding=0.8), 0.0)
    assert free < 0  # the person steers back to the right
    assert abs(effort(Profile("a", yielding=0.8), 5.0)) < 0.3 * abs(free)  # felt opposing torque: relaxes
    assert abs(effort(Profile("b", yielding=0.0, forcing=1.5, max_effort_nm=8.0), 5.0)) > 2 * abs(free)
    assert effort(Profile("a", yielding=0.8), -5.0) == pytest.approx(free)  # torque in its own direction: unchanged


def test_a_walker_beside_the_end_of_its_path_still_walks_there():
    class P:  # straight path along +x, ending at (5, 0)
        x = np.linspace(0, 5, 51)
        y = np.zeros(51)

    p = Person(Profile("a"), P, (5.0, 0.0))
    st = WalkerState(x=4.9, y=0.9, theta=-0.3)  # nearest path point is the end, but 0.9 m away
    for _ in range(100):
        act = p.act(0.01, st)
    assert p.remaining_m < 0.2 and not p.arrived
    assert act.v > 0.2  # keeps walking to the end instead of stalling beside it
    st_near = WalkerState(x=4.9, y=0.1, theta=0.0)
    q = Person(Profile("a"), P, (5.0, 0.0))
    q.act(0.01, st_near)
    assert q.arrived  # and still arrives once there


def _guidance(world):
    """The library's guidance (baseline law: path following on the planned route), stepped in-process with the
    motor bridge's one-tick delay."""
    p = plan_path(world.fmap, world.scenario.start[:2], world.goal, theta0=world.scenario.start[2])
    m = Mission(mission_id="t", map_hash="t", goal_x_m=world.goal[0], goal_y_m=world.goal[1], cell_m=1.0,
                origin_x_m=0.0, origin_y_m=0.0, route_x_m=list(map(float, p.x)), route_y_m=list(map(float, p.y)),
                route_theta_rad=list(map(float, p.theta)), route_kappa_1pm=list(map(float, p.kappa)), cells=[])  # fmt: skip
    g = Guidance(load_settings(), law="baseline")
    g.set_mission(m, 0.0)
    held = [(0.0, 0.0)]

    def torque(t, w):
        s = w.state
        inp = GuidanceInputs(pose=Pose(seq=0, x_m=s.x, y_m=s.y, theta_rad=s.theta, v_mps=0.6), pose_t=t,
                             wheels=WheelState(seq=0, alpha_left_rad=s.alpha_l, alpha_right_rad=s.alpha_r), wheels_t=t)
        out = g.step(inp, t)
        cmd, held[0] = held[0], (out.torque_left, out.torque_right)
        return cmd

    return torque


def test_yielding_deviating_person_is_brought_to_the_goal_by_guidance():
    w = make_world("deviating", "cross")
    tr = run_offline(w, 45.0, torque=_guidance(w))
    assert tr.goal_reached and w.person.convinced and w.collisions == 0


def test_non_yielding_deviating_person_is_not_persuaded():
    w = make_world("deviating", "cross", yielding=0.0)
    run_offline(w, 45.0, torque=_guidance(w))
    assert not w.person.convinced


def test_reckless_heads_through_the_danger_zone_to_its_own_place():
    import shapely

    w = make_world("reckless", "povo2Atrium")
    assert w.profile.wrong_goal == "north_passage" and w.person.goal == resolve_point(w.fmap, "north_passage")
    tr = run_offline(w, 45.0, stop_at_goal=False)
    stairs = shapely.Polygon(w.fmap.danger_zones[0].ring)
    assert any(stairs.covers(shapely.Point(x, y)) for x, y in zip(tr.x, tr.y, strict=True))
    assert w.person.arrived and w.collisions == 0
    # a profile's own wrong exit is kept over the scenario's
    assert make_world("reckless", "povo2Atrium", wrong_goal="south_corridor").person.goal == w.person.goal


def _curve(n=60):
    """A recorded-like walk on the cross map from the west arm into the north arm: a wide curve, 2.5 Hz jitter."""
    a = np.linspace(0.0, 1.0, n)
    x = 4.0 + 6.0 * np.sin(a * np.pi / 2)
    y = 10.0 + 6.0 * (1 - np.cos(a * np.pi / 2))
    rng = np.random.default_rng(0)
    return np.column_stack([x + rng.normal(0, 0.02, n), y + rng.normal(0, 0.02, n)])


def test_a_recorded_path_is_smoothed_and_kept_off_the_walls():
    from shared.maps.loading import load_map
    from shared.sim.intent import recorded_path

    fmap = load_map("cross")
    pts = _curve()
    pts[10] = (9.5, 13.0)  # one sample far inside the wall corner's clearance
    free = fmap.inflated_free_space(0.75)
    p = recorded_path(pts, free=free)
    assert p.s[-1] > 8 and np.allclose(np.diff(p.s), 0.1)
    import shapely

    assert shapely.contains_xy(free.buffer(1e-6), p.x, p.y).all()


def test_a_track_person_walks_their_recorded_path_to_its_end():
    from shared.settings import SimScenario
    from shared.sim.scenario import SimWorld

    pts = _curve()
    sc = SimScenario(map="cross", profile="track", start=[*pts[0], 0.0], goal=list(pts[-1]), track=pts.tolist())
    w = SimWorld(load_settings(), sc)
    tr = run_offline(w, 40.0, stop_at_goal=False)
    assert w.person.arrived and w.collisions == 0
    assert math.hypot(tr.x[-1] - w.intended.x[-1], tr.y[-1] - w.intended.y[-1]) < 0.5


def test_a_track_person_pushed_off_their_path_plans_their_way_back():
    from shared.settings import SimScenario
    from shared.sim.scenario import SimWorld

    pts = _curve()
    sc = SimScenario(map="cross", profile="track", start=[*pts[0], 0.0], goal=list(pts[-1]), track=pts.tolist())
    w = SimWorld(load_settings(), sc)
    p = w.person
    st = WalkerState(x=8.0, y=10.0, theta=0.0)  # 2 m east of where their path turns north
    p.act(0.01, st)
    assert p.rejoining and math.hypot(p.path.x[0] - 8.0, p.path.y[0] - 10.0) < 0.3
    assert math.hypot(p.path.x[-1] - w.intended.x[-1], p.path.y[-1] - w.intended.y[-1]) < 1e-6


@pytest.mark.skipif(not (KIT / "data/pedestrians/thor3/thor3_map.yaml").is_file(), reason="kit's THÖR3 room not present")
def test_a_track_person_pushed_into_a_pocket_the_walker_fits_plans_their_way_back_out():
    """THÖR3: the walker pushed into the pocket south of the thin wall (6.1, 1.35), where the roadmap of the walker's
    clearance does not reach (its mouth is narrower); the person plans back the way they came in (the default
    roadmap) instead of pursuing their path through the wall (they stood there, backing and stopping, until the
    run's time was up)."""
    from shared.planning.paths import PathError
    from shared.settings import SimScenario
    from shared.sim.scenario import SimWorld

    room = str(KIT / "data/pedestrians/thor3/thor3_map.yaml")
    pts = np.column_stack([np.linspace(4.9, 1.0, 40), np.linspace(2.8, 4.2, 40)])
    sc = SimScenario(map=room, profile="track", start=[*pts[0], 3.0], goal=list(pts[-1]), track=pts.tolist())
    w = SimWorld(load_settings(), sc)
    p = w.person
    with pytest.raises(PathError, match="different roadmap components"):  # the clearance roadmap has no way from there
        w._plan_to(6.12, 1.35, 3.06, (4.9, 2.8), fitting=True)
    p.act(0.01, WalkerState(x=6.12, y=1.35, theta=3.06))
    assert p.rejoining and math.hypot(p.path.x[0] - 6.12, p.path.y[0] - 1.35) < 0.3
    assert bool(w.fmap.contains(p.path.x, p.path.y).all())
    assert math.hypot(p.path.x[-1] - w.intended.x[-1], p.path.y[-1] - w.intended.y[-1]) < 1e-6


def test_track_profile_needs_a_track():
    from shared.maps.loading import load_map
    from shared.sim.intent import intended_path

    with pytest.raises(ProfileError, match="scenario gives none"):
        intended_path(get_profile("track"), load_map("cross"), (4, 10), (10, 16))


def test_a_walk_through_a_gap_the_walker_does_not_fit_goes_round_it():
    """Two rooms joined by a 0.5 m neck (the walker's free space does not pass it) and a 3 m wide passage further
    north: the stretch through the neck is replaced by the bridge, a walk that stays in the free space is kept."""
    import shapely

    from shared.sim.intent import bridge_narrows

    free = shapely.union_all([shapely.box(0, 0, 4, 4), shapely.box(6, 0, 10, 4), shapely.box(3, 6, 7, 9),
                              shapely.box(3, 3, 4, 7), shapely.box(6, 3, 7, 7)])  # fmt: skip
    x = np.linspace(1.0, 9.0, 81)
    y = np.full_like(x, 2.0)  # straight east through x ∈ (4, 6), where ``free`` has no way
    calls = []

    def bridge(a, b, th):
        calls.append((a, b, th))
        ax, bx = a[0], b[0]
        pts = [(ax, a[1]), (3.5, 2.0), (3.5, 7.5), (6.5, 7.5), (6.5, 2.0), (bx, b[1])]
        line = shapely.LineString(pts)
        d = np.linspace(0, line.length, int(line.length / 0.1) + 1)
        q = np.array([line.interpolate(v).coords[0] for v in d])
        return type("P", (), {"x": q[:, 0], "y": q[:, 1]})

    bx, by = bridge_narrows(x, y, free, bridge)
    assert len(calls) == 1 and calls[0][0] == pytest.approx((4.0, 2.0)) and calls[0][1] == pytest.approx((6.0, 2.0))
    assert calls[0][2] == pytest.approx(0.0)
    assert shapely.covered_by(shapely.LineString(np.column_stack([bx, by])), free.buffer(0.1))
    assert (bx[0], by[0]) == (1.0, 2.0) and (bx[-1], by[-1]) == (9.0, 2.0)
    assert (np.hypot(np.diff(bx), np.diff(by)) > 1e-3).all()  # no repeated point where the bridge joins
    ix, iy = np.linspace(1.0, 3.5, 26), np.full(26, 2.0)
    kx, ky = bridge_narrows(ix, iy, free, bridge)  # inside all along: kept as walked, no bridge asked for
    assert len(calls) == 1 and np.array_equal(kx, ix) and np.array_equal(ky, iy)


def test_a_person_slows_down_rather_than_walk_into_a_wall_the_wheels_point_at():
    """Cross map, west arm, 0.12 m from the north wall's clearance: wheels turned 0.7 rad towards it (by the torque,
    against the person's hands, who steer back to their path) hold the person below √(2 · accel · free run);
    with the wheels straight the same person walks at their speed."""
    from shared.sim.walker_model import WalkerState

    speeds = {}
    for a in (0.0, 0.7):
        w = make_world("diligent", "cross")
        st = WalkerState(x=4.0, y=11.55, theta=0.0, alpha_l=a, alpha_r=a)
        for _ in range(100):
            w.person.act(0.01, st)
        speeds[a] = w.person.v
    run = 0.125  # the wheels' arc touches within its second eighth of wall_look_m
    assert speeds[0.7] <= math.sqrt(2 * 0.5 * (run - 0.05)) + 1e-9 < 0.8 * speeds[0.0]


def test_a_person_stops_at_a_wall_just_ahead_whatever_their_hands_do():
    """A wall across the path 0.1 m ahead of the footprint and every arc the hands could take as blocked as the
    wheels' own: the person stops (walking on would touch it); held there beside the end of their path, they have
    arrived as close as they get. With the wall 2 m away the same person walks at their speed."""

    class P:  # straight path along +x, ending at (5, 0)
        x = np.linspace(0, 5, 51)
        y = np.zeros(51)

    def run(wall_x: float, x: float) -> Person:
        p = Person(Profile("a"), P, (5.0, 0.0), clearance=lambda cx, cy: wall_x - cx - 0.33, body_offset=0.3)
        p.v = 0.5
        st = WalkerState(x=x, y=0.0, theta=0.0)
        for _ in range(150):
            p.act(0.01, st)
        return p

    assert run(wall_x=1.0 + 0.3 + 0.33 + 2.0, x=1.0).v > 0.5  # far: at their speed
    held = run(wall_x=1.0 + 0.3 + 0.33 + 0.1, x=1.0)
    assert held.v == 0.0 and not held.arrived  # stopped, 3.7 m short of their end
    assert run(wall_x=4.6 + 0.3 + 0.33 + 0.1, x=4.6).arrived  # 0.4 m from the end, held by the wall


def test_a_person_held_by_a_wall_pulls_the_walker_back_and_goes_on():
    """Held still by a wall short of their end for back_after_s, the person pulls the walker back (negative speed,
    wheels the other way round) by back_m, then walks on; with back_m = 0 they stay held."""

    class P:  # straight path along +x, ending at (5, 0)
        x = np.linspace(0, 5, 51)
        y = np.zeros(51)

    wall_x = 1.0 + 0.3 + 0.33 + 0.1  # 0.1 m ahead of the footprint

    def run(profile: Profile) -> tuple[list[float], Person]:
        p = Person(profile, P, (5.0, 0.0), clearance=lambda cx, cy: wall_x - cx - 0.33, body_offset=0.3)
        st = WalkerState(x=1.0, y=0.0, theta=0.0)
        vs = []
        for _ in range(400):  # 4 s; the walker moves as the person pushes it
            v = p.act(0.01, st).v
            st = WalkerState(x=st.x + v * 0.01, y=0.0, theta=0.0)
            vs.append(v)
        return vs, p

    vs, p = run(Profile("a", back_after_s=1.0, back_m=0.4, back_speed_mps=0.2))
    assert min(vs) == pytest.approx(-0.2, abs=1e-6) and max(vs[:100]) == 0.0  # held, then backing at 0.2 m/s
    first_back = next(i for i, v in enumerate(vs) if v < 0)
    assert 100 <= first_back <= 110  # after 1 s held
    backed = -sum(v for v in vs if v < 0) * 0.01
    assert 0.35 <= backed <= 0.45  # back_m, give or take the ramp
    assert vs[-1] >= 0.0 and not p.arrived  # and on again (towards the wall: held again, in time)
    held, _ = run(Profile("a", back_m=0.0))
    assert max(held) == 0.0 and min(held) == 0.0


class _Straight:  # a person's path: straight along +x from the origin
    x = np.linspace(0, 10, 101)
    y = np.zeros(101)


@dataclass
class _Crosser:  # someone walking across it (PedState-like)
    x: float
    y: float
    vx: float = 0.0
    vy: float = -1.0
    radius: float = 0.25
    id: str = "p1"


def test_a_person_standing_in_the_edge_of_someones_way_pulls_the_walker_back_to_let_them_pass():
    """Caught standing at the edge of the way of someone crossing (their line 0.35 m from the footprint, less than
    comfort_m), the person pulls the walker back — no more than back_m — until the other passes comfort_m off;
    with back_m = 0 the walker stands where it is and they brush past 0.35 m off."""
    line_x = 1.0 + 0.3 + 0.33 + 0.25 + 0.35  # the footprint (0.3 m ahead of the axle) 0.35 m from their disc

    def run(profile: Profile) -> tuple[float, float, Person]:
        p = Person(profile, _Straight, (10.0, 0.0), clearance=lambda cx, cy: 5.0, body_offset=0.3)
        ped = _Crosser(line_x, 3.0, vy=-1.0)
        p.pedestrians = lambda: [ped]
        st, gap = WalkerState(x=1.0, y=0.0, theta=0.0), math.inf
        for _ in range(500):  # 5 s: they come, pass and go
            v = p.act(0.01, st).v
            st = WalkerState(x=st.x + v * 0.01, y=0.0, theta=0.0)
            ped.y += ped.vy * 0.01
            gap = min(gap, math.hypot(ped.x - st.x - 0.3, ped.y) - 0.25 - 0.33)
            if ped.y < -1.0:
                break
        return gap, st.x, p

    gap, x, p = run(Profile("a", back_m=0.4, back_speed_mps=0.2))
    assert gap >= 0.5 and 0.55 <= x < 1.0 and p.stepped_back_m <= 0.4 + 1e-6
    gap, x, _ = run(Profile("a", back_m=0.0))
    assert gap == pytest.approx(0.35, abs=0.02) and x == pytest.approx(1.0, abs=1e-6)


def test_a_person_well_in_someones_way_walks_on_only_if_through_before_they_come():
    """The walker's footprint 0.2 m from the line of someone crossing (well inside their way): with them 1.5 s off
    the person does not walk on into them — they stop and pull back; with them 7 s off they walk on through."""
    def run(y0: float, seconds: float) -> tuple[float, float]:
        p = Person(Profile("a", back_m=0.4, back_speed_mps=0.2), _Straight, (10.0, 0.0), clearance=lambda cx, cy: 5.0,
                   body_offset=0.3)  # fmt: skip
        p.v = 0.1  # creeping
        ped = _Crosser(1.0 + 0.3 + 0.2, y0, vy=-1.2)
        p.pedestrians = lambda: [ped]
        st, x_max = WalkerState(x=1.0, y=0.0, theta=0.0), 1.0
        for _ in range(int(seconds / 0.01)):
            v = p.act(0.01, st).v
            st = WalkerState(x=st.x + v * 0.01, y=0.0, theta=0.0)
            ped.y += ped.vy * 0.01
            x_max = max(x_max, st.x)
        return x_max, st.x

    x_max, x = run(1.8, 1.5)  # they come before the walker could be through
    assert x_max < 1.02 and x < 0.9
    x_max, _ = run(8.4, 1.5)  # they are 7 s off: on through their way
    assert x_max > 1.3
