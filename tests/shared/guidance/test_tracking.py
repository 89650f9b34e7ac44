"""Obstacle tracking (shared.guidance.tracking): scans → clusters → people; detections → tracks with ids,
velocities and covariances; expiry and caps."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared.bus.messages import DynamicObstacle, decode, encode
from shared.guidance.detour import WallCheck
from shared.guidance.tracking import (
    Detection,
    ScanParams,
    Tracker,
    TrackerParams,
    cluster_scan,
    relative_detections,
    scan_detections,
    scan_points,
)
from shared.sim.crowd import PedState
from shared.sim.range_sensor import simulate_scan
from tests.factories import corridor_map


def walk(tr: Tracker, x0: float, y0: float, vx: float, vy: float, seconds: float, *, sigma: float = 0.05, seed: int = 0,
         t0: float = 0.0, rate: float = 10.0) -> float:  # fmt: skip
    rng = np.random.default_rng(seed)
    t = t0
    while t < t0 + seconds - 1e-9:
        tt = t - t0
        tr.update([Detection(x0 + vx * tt + rng.normal(0, sigma), y0 + vy * tt + rng.normal(0, sigma), 0.3, 0.08)], t)
        t += 1.0 / rate
    return t


def test_a_person_walking_at_constant_velocity_is_one_track_with_their_velocity() -> None:
    tr = Tracker(TrackerParams())
    t = walk(tr, 2.0, 1.0, 1.2, -0.4, 3.0)
    (track,) = tr.confirmed()
    assert track.tid == "t1" and track.hits == 30
    (o,) = tr.obstacles(t, ttl_s=0.5)
    assert o.obstacle_id == "t1" and o.vx_mps == pytest.approx(1.2, abs=0.15) and o.vy_mps == pytest.approx(-0.4, abs=0.15)
    assert o.x_m == pytest.approx(2.0 + 1.2 * t, abs=0.15) and o.y_m == pytest.approx(1.0 - 0.4 * t, abs=0.15)
    cov = np.array(o.cov).reshape(4, 4)
    assert np.allclose(cov, cov.T) and np.all(np.linalg.eigvalsh(cov) > 0) and cov[0, 0] < 0.05 ** 2 * 4
    assert decode(encode(o), DynamicObstacle) == o  # a valid bus message


def test_two_people_crossing_keep_their_ids_a_lost_one_expires() -> None:
    tr = Tracker(TrackerParams(timeout_s=0.6))
    rng = np.random.default_rng(1)
    for k in range(40):  # A walks east along y = 0, B north along x = 4: they cross near t = 2 s at (4, 0) ± 0.6 m
        t = 0.1 * k
        tr.update([Detection(1.6 + 1.2 * t + rng.normal(0, 0.03), rng.normal(0, 0.03)),
                   Detection(4.0 + rng.normal(0, 0.03), -3.0 + 1.2 * t + 0.6 + rng.normal(0, 0.03))], t)  # fmt: skip
    ids = {round(tr_.x[2]): tr_.tid for tr_ in tr.confirmed()}
    assert len(tr.tracks) == 2 and ids == {1: "t1", 0: "t2"}  # t1 still moves east (vx ≈ 1.2), t2 north
    tr.update([Detection(1.6 + 1.2 * 4.0, 0.0)], 4.0)  # B unseen from now on
    assert [x.tid for x in tr.confirmed()] == ["t1", "t2"]
    tr.update([], 4.55)  # B last seen at 3.9 s, A at 4.0 s
    assert [x.tid for x in tr.tracks] == ["t1"] and tr.expired == 1


def test_a_track_is_published_only_once_confirmed_and_the_caps_hold() -> None:
    tr = Tracker(TrackerParams(confirm_hits=2, max_tracks=5, max_detections=8))
    tr.update([Detection(0.0, 0.0)], 0.0)
    assert tr.obstacles(0.0, ttl_s=0.5) == []
    tr.update([Detection(0.05, 0.0)], 0.1)
    assert [o.obstacle_id for o in tr.obstacles(0.1, ttl_s=0.5)] == ["t1"]
    tr.update([Detection(3.0 * i, 10.0) for i in range(20)], 0.2)  # 20 far apart at once
    assert len(tr.tracks) == 5 and tr.dropped == 12 + 4  # 12 beyond max_detections, 4 beyond max_tracks


def test_relative_detections_go_through_the_walkers_pose() -> None:
    (d,) = relative_detections([(2.0, 1.0)], (1.0, 1.0, math.pi / 2), offset=0.35)
    assert (d.x, d.y) == pytest.approx((0.0, 3.35))


def test_a_scan_of_a_corridor_with_a_person_gives_that_person_and_no_wall() -> None:
    fmap = corridor_map()
    walls = WallCheck(fmap)
    person = PedState("q", 7.0, 3.1, 0.0, 0.0, 0.25)
    pose = (3.0, 2.5, 0.0)
    ang, rng = simulate_scan(walls.checker.segments, [person], pose, beams=540, sigma_m=0.01, rng=np.random.default_rng(0))
    assert (rng > 0).sum() > 400  # walls everywhere in view
    dets, wide = scan_detections(ang, rng, 0.05, 10.0, pose, (0.35, 0.0, 0.0), ScanParams(), walls)
    (d,) = dets
    assert math.hypot(d.x - 7.0, d.y - 3.1) < 0.12 and 0.25 <= d.radius < 0.45 and wide == 0
    # without the map the walls are long clusters: too wide to be people
    dets, wide = scan_detections(ang, rng, 0.05, 10.0, pose, (0.35, 0.0, 0.0), ScanParams(), None)
    assert len(dets) == 1 and wide >= 2


def test_clusters_split_at_gaps_and_noise_is_dropped() -> None:
    pts = np.array([[0, 0], [0.1, 0], [0.2, 0], [1.0, 0], [2.0, 0], [2.1, 0]], float)
    assert [len(c) for c in cluster_scan(pts, 0.25, 2)] == [3, 2]
    a = np.array([0.0, 0.1, 0.2, 0.3])
    pts = scan_points(a, [1.0, 0.0, 50.0, 1.0], 0.05, 30.0, (0.0, 0.0, 0.0))
    assert len(pts) == 2  # no return (0) and beyond the range are not points
