"""Walker model: kinematics (eq. 1), steering dynamics, encoders, walls."""

import math

import numpy as np
import pytest

from shared.guidance.kinematics import ackermann_angles, central_angle
from shared.maps.loading import load_map
from shared.settings import SimScenario, load_settings
from shared.sim.scenario import SimWorld
from shared.sim.walker_model import Walker, WalkerParams, WalkerState, Walls


def test_straight_push_goes_straight():
    w = Walker(WalkerParams(encoder_sigma=0.0), WalkerState(x=1.0, y=2.0, theta=0.3))
    dl = dr = 0.0
    for _ in range(500):
        st = w.step(0.01, 0.6, 0.0, 0.0, 0.0, 0.0)
        dl += st.d_left_m
        dr += st.d_right_m
    s = w.state
    assert s.theta == pytest.approx(0.3, abs=1e-12)
    assert s.x == pytest.approx(1.0 + 3.0 * math.cos(0.3), abs=1e-9)
    assert s.y == pytest.approx(2.0 + 3.0 * math.sin(0.3), abs=1e-9)
    per_tick = 2 * math.pi * 0.1 / 4096
    assert abs(dl - 3.0) < per_tick and abs(dr - 3.0) < per_tick  # quantised, never more than one tick off


@pytest.mark.parametrize("alpha", [0.15, 0.4, -0.3])
def test_fixed_steering_angle_gives_expected_radius(alpha):
    p = WalkerParams(encoder_sigma=0.0)
    al, ar = ackermann_angles(math.tan(alpha) / p.wheelbase_m, 1.0, p.wheelbase_m, p.track_m)
    assert central_angle(al, ar, p.wheelbase_m, p.track_m) == pytest.approx(alpha, abs=1e-9)
    w = Walker(p, WalkerState(alpha_l=al, alpha_r=ar))
    pts = []
    for _ in range(2000):
        w.step(0.01, 0.5, 0.0, 0.0, 0.0, 0.0)
        pts.append((w.state.x, w.state.y))
    pts = np.array(pts)
    # circle fit (algebraic): x² + y² + D x + E y + F = 0
    A = np.column_stack([pts[:, 0], pts[:, 1], np.ones(len(pts))])
    b = -(pts**2).sum(1)
    D, E, F = np.linalg.lstsq(A, b, rcond=None)[0]
    R = math.sqrt(D**2 / 4 + E**2 / 4 - F)
    assert R == pytest.approx(p.wheelbase_m / math.tan(abs(alpha)), rel=1e-3)
    assert (w.state.omega > 0) == (alpha > 0)  # positive angle turns left (CCW)


def test_steering_dynamics_inertia_friction_and_limit():
    p = WalkerParams(inertia=0.5, friction=1.0, alpha_limit_rad=1.2)
    w = Walker(p)
    w.step(0.01, 0.0, 1.0, 1.0, 0.0, 0.0)
    assert w.state.rate_l == pytest.approx(1.0 / 0.5 * 0.01)  # J α̈ = τ
    for _ in range(1000):  # steady rate τ / c, then the limit
        w.step(0.01, 0.0, 1.0, 0.0, 0.0, 1.0)
    assert w.state.alpha_l == pytest.approx(1.2) and w.state.rate_l == 0.0
    assert w.state.alpha_r == pytest.approx(1.2)  # the person's effort alone also steers
    w2 = Walker(p)
    for _ in range(250):  # 5 time constants J/c
        w2.step(0.01, 0.0, 0.5, -0.5, 0.0, 0.0)
    assert w2.state.rate_l == pytest.approx(0.5 / 1.0, rel=0.02) and w2.state.rate_r == pytest.approx(-0.5, rel=0.02)


def test_encoder_noise_and_quantisation():
    w = Walker(WalkerParams(encoder_sigma=0.01), seed=3)
    per_tick = 2 * math.pi * 0.1 / 4096
    for _ in range(50):
        st = w.step(0.01, 0.6, 0.0, 0.0, 0.0, 0.0)
        assert st.d_left_m / per_tick == pytest.approx(round(st.d_left_m / per_tick))
        assert isinstance(st.ticks_left, int)


def test_walls_stop_the_walker_and_never_tunnel():
    fmap = load_map("cross")
    walls = Walls.from_map(fmap, 0.33)
    # heading north in the west arm: the arm's wall is at y = 12
    w = Walker(WalkerParams(), WalkerState(x=4.0, y=10.0, theta=math.pi / 2), walls=walls)
    hits = 0
    for _ in range(400):
        st = w.step(0.05, 2.0, 0.0, 0.0, 0.0, 0.0)  # 10 cm per step: would cross the wall without the swept check
        hits += st.collided
        cx, cy = w.body_centre()
        assert cy <= 12.0 - 0.33 + 1e-6
    assert hits > 0 and w.state.v == 0.0
    assert w.state.y == pytest.approx(12.0 - 0.33 - 0.3, abs=0.01)


def test_swept_segment_catches_a_thin_wall():
    from shapely.geometry import box

    free = box(0, 0, 10, 10).difference(box(4.9, 0, 5.1, 10))  # a 20 cm wall across the floor
    walls = Walls(free, 0.1)
    w = Walker(WalkerParams(body_offset_m=0.0), WalkerState(x=3.0, y=5.0, theta=0.0), walls=walls)
    st = w.step(1.0, 4.0, 0.0, 0.0, 0.0, 0.0)  # one 4 m step would jump straight over it
    assert st.collided and w.state.x < 4.9 - 0.1 + 1e-6


def test_collision_reported_once_per_contact_as_event():
    s = load_settings()
    sc = SimScenario(map="cross", start=[4.0, 10.0, math.pi / 2], goal=[10.0, 18.0], profile="diligent")
    world = SimWorld(s, sc)
    from shared.sim.people import PersonAct

    world.person.act = lambda dt, st, tl=0.0, tr=0.0: PersonAct(0.6, 0.0, 0.0, 0.0, 0.0, 0.0, False)  # pushes north
    kinds = []
    for _ in range(1000):
        kinds += [k for k, _ in world.step(0.01, 0.0, 0.0).events]
    assert kinds.count("collision") == 1 and world.collisions == 1


def test_the_footprint_is_a_circle_round_a_wall_corner():
    """Passing the corner of a square pillar diagonally with 5 cm between the footprint circle and the corner is no
    contact (a square-cornered, mitred footprint region would stop the walker ≈ 0.14 m short); 5 cm closer is."""
    from shapely.geometry import box

    free = box(0, 0, 10, 10).difference(box(5, 5, 6, 6))
    walls = Walls(free, 0.33)
    d = 0.33 + 0.05  # footprint centre to the pillar's corner (5, 5) at the closest point of the line below
    for off, hit in ((d, False), (d - 0.1, True)):
        # heading south-east past the pillar's south-west corner (5, 5): closest to it, off along the diagonal
        x0, y0 = 5.0 - off / math.sqrt(2) - 3.0 / math.sqrt(2), 5.0 - off / math.sqrt(2) + 3.0 / math.sqrt(2)
        w = Walker(WalkerParams(body_offset_m=0.0), WalkerState(x=x0, y=y0, theta=-math.pi / 4), walls=walls)
        hits = sum(w.step(0.02, 1.0, 0.0, 0.0, 0.0, 0.0).collided for _ in range(300))
        assert (hits > 0) is hit
        if not hit:
            assert walls.clearance(*w.body_centre()) > 0
