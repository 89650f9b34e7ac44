"""The simulated range sensor and laser (shared.sim.range_sensor): range, field of view, occlusion by walls and
by nearer people, dropouts, noise; rays against walls and bodies."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared.guidance.detour import WallCheck
from shared.maps.model import FloorMap
from shared.sim.crowd import PedState
from shared.sim.range_sensor import RangeSensor, RangeSensorParams, simulate_scan
from tests.factories import corridor_map, sq

EXACT = RangeSensorParams(range_m=8.0, fov_rad=math.pi, sigma_m=0.0, dropout=0.0, offset_m=0.35)


def ped(pid: str, x: float, y: float, r: float = 0.25) -> PedState:
    return PedState(pid, x, y, 0.0, 0.0, r)


def test_people_in_range_and_view_are_seen_where_they_are_in_the_sensor_frame() -> None:
    s = RangeSensor(EXACT)
    seen = s.detect(1.0, 2.0, math.pi / 2, [ped("a", 1.0, 5.35), ped("behind", 1.0, 0.5), ped("far", 1.0, 12.0),
                                            ped("left", -1.0, 2.35)])  # fmt: skip
    assert [(i, round(dx, 6), round(dy, 6)) for i, dx, dy in seen] == [("left", 0.0, 2.0), ("a", 3.0, 0.0)]


def test_walls_and_nearer_people_hide_people_behind_them() -> None:
    room = FloorMap("room", sq(0, 0, 10, 10), obstacles=(sq(4, 4, 5, 6),))  # a pillar in the middle
    s = RangeSensor(EXACT, WallCheck(room))
    people = [ped("behind-pillar", 7.0, 5.0), ped("front", 3.0, 2.0), ped("shadowed", 6.0, 2.0), ped("clear", 6.0, 3.0)]
    seen = {i for i, _dx, _dy in s.detect(0.65, 2.0, 0.0, people)}
    assert seen == {"front", "clear"} and s.hidden == 2
    no_occlusion = RangeSensor(RangeSensorParams(**{**EXACT.__dict__, "occlusion": False}), WallCheck(room))
    assert len(no_occlusion.detect(0.65, 2.0, 0.0, people)) == 4


def test_dropouts_and_noise_have_the_configured_rates() -> None:
    s = RangeSensor(RangeSensorParams(range_m=8.0, fov_rad=math.pi, sigma_m=0.05, dropout=0.2, offset_m=0.0), seed=3)
    xs = []
    for _ in range(2000):
        xs += [dx for _i, dx, _dy in s.detect(0.0, 0.0, 0.0, [ped("a", 4.0, 0.0)])]
    assert 0.17 < 1 - len(xs) / 2000 < 0.23
    assert abs(np.mean(xs) - 4.0) < 0.01 and 0.045 < np.std(xs) < 0.055


def test_a_simulated_scan_hits_the_nearest_wall_or_body() -> None:
    walls = WallCheck(corridor_map())
    ang, r = simulate_scan(walls.checker.segments, [ped("a", 6.0, 2.5, 0.3)], (2.65, 2.5, 0.0), beams=181,
                           fov_rad=math.pi, range_m=10.0, sigma_m=0.0, offset_m=0.35)  # fmt: skip
    mid = int(np.argmin(abs(ang)))
    assert r[mid] == pytest.approx(6.0 - 0.3 - 3.0, abs=1e-6)
    left = int(np.argmin(abs(ang - math.pi / 2)))
    assert r[left] == pytest.approx(2.5, abs=1e-6)  # the corridor's wall at y = 5
    far = simulate_scan(walls.checker.segments, [], (2.65, 2.5, 0.0), beams=3, fov_rad=0.2, range_m=5.0, sigma_m=0.0)[1]
    assert np.all(far == 0.0)  # the far end (18 m) is beyond the range: no return

