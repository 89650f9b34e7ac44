"""The simulated person's sense of the walls (shared/sim/wall_sense.py), without a person: a straight wall across
the way at x = 2 (the clearance of a point is its distance to it)."""

import math

import pytest

from shared.sim.profiles import Profile
from shared.sim.walker_model import WalkerState
from shared.sim.wall_sense import WallSense

WALL_X = 2.0


def sense(**profile: float) -> WallSense:
    return WallSense(Profile("p", **profile), lambda x, y: WALL_X - x, 0.6, 0.5, 1.2, 0.3)


def test_free_run_is_the_distance_to_the_wall_along_the_arc_and_inf_beyond_the_look():
    w = sense()
    # the body (0.3 m ahead) at 1.2 m, the wall 0.8 m on: sampled every 1/8 of the 1 m look, a sample short of it
    assert w.free_run(WalkerState(x=0.9), 0.0) == pytest.approx(0.75)
    assert w.free_run(WalkerState(x=0.0), 0.0) == math.inf  # farther than the look
    assert w.free_run(WalkerState(x=0.9, theta=math.pi), 0.0) == math.inf  # facing away
    assert w.free_run(WalkerState(x=1.2), 0.0, back=True) == math.inf  # nothing behind


def test_steer_keeps_the_arc_off_the_wall_and_says_it_is_avoiding():
    w = sense()
    far = WalkerState(x=-3.0)
    assert w.steer(far, 0.0) == 0.0 and not w.avoiding
    near = WalkerState(x=0.9, theta=0.3)  # heading into the wall, a little to the left
    a = w.steer(near, 0.0)
    assert w.avoiding and a > 0.0  # turns further left, along the wall
    assert w.arc_clearance(near, a) > w.arc_clearance(near, 0.0)


def test_a_wall_just_ahead_stops_them_then_they_back_out_and_walk_on():
    w = sense(back_after_s=0.5, back_m=0.3, back_speed_mps=0.2)
    st = WalkerState(x=WALL_X - 0.3 - 0.05)
    v, arrived = w.limit_speed(st, 0.02, 0.0, 0.6, 0.0, end_d=5.0, arrived=False)
    assert v == 0.0 and not arrived and not w.backing
    for _ in range(30):  # held still 0.6 s
        v, arrived = w.limit_speed(st, 0.02, 0.0, 0.6, 0.0, end_d=5.0, arrived=False)
    assert w.backing and w.backing_m == pytest.approx(0.3)
    v, _ = w.limit_speed(st, 0.02, 0.0, 0.6, 0.0, end_d=5.0, arrived=False)
    assert v == pytest.approx(-0.2)
    for _ in range(100):  # rolled back at 0.2 m/s: 0.3 m in 1.5 s, then on
        v, _ = w.limit_speed(st, 0.02, 0.0, 0.6, -0.2, end_d=5.0, arrived=False)
    assert not w.backing and v == 0.0


def test_held_by_a_wall_beside_the_end_of_their_path_they_have_arrived():
    w = sense()
    v, arrived = w.limit_speed(WalkerState(x=WALL_X - 0.3 - 0.05), 0.02, 0.0, 0.6, 0.0, end_d=0.4, arrived=False)
    assert v == 0.0 and arrived and not w.backing
