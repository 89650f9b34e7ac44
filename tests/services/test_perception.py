"""The perception service as a real process: laser scans or the simulated world's people in, tracked obstacles out;
bad input rejected and counted, never a crash, never an obstacle from it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared.bus.messages import DynamicObstacle, LaserScan, PersonState, Pose, SimPedestrians
from shared.guidance.detour import WallCheck
from shared.sim.crowd import PedState
from shared.sim.range_sensor import simulate_scan
from tests.factories import corridor_map, corridor_map_file, wait_subscribed, wait_until

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def map_file(tmp_path) -> str:  # noqa: ANN001
    return corridor_map_file(tmp_path)[0]


def test_laser_scans_become_tracked_obstacles_with_ids_and_velocities(harness, tmp_path):  # noqa: ANN001
    harness.start("perception", env={"HUMANAV_PERCEPTION__SOURCE": "scan", "HUMANAV_MAPS__ACTIVE": map_file(tmp_path),
                                     "HUMANAV_BUS__STATUS_PERIOD_S": "0.2"})  # fmt: skip
    obs = harness.collect(harness.keys.obstacles, DynamicObstacle)
    wait_subscribed(harness, harness.keys.scan, harness.keys.pose)
    walls = WallCheck(corridor_map())
    rng = np.random.default_rng(0)
    pose = Pose(seq=0, x_m=3.0, y_m=2.5, theta_rad=0.0)
    seq = 0

    def frame(t: float) -> None:
        nonlocal seq
        person = PedState("q", 9.0, 0.8 + 1.0 * t, 0.0, 1.0, 0.25)  # crossing the corridor northwards at 1 m/s
        ang, r = simulate_scan(walls.checker.segments, [person], (3.0, 2.5, 0.0), beams=360, sigma_m=0.01, rng=rng)
        harness.publish(harness.keys.pose, pose.model_copy(update={"seq": seq}))
        harness.publish(harness.keys.scan, LaserScan(seq=seq, angles_rad=[float(a) for a in ang],
                                                     ranges_m=[float(v) for v in r], range_max_m=10.0, sensor_x_m=0.35))
        seq += 1

    import time

    t0 = time.monotonic()
    while time.monotonic() - t0 < 2.0:
        frame(time.monotonic() - t0)
        time.sleep(0.05)
    o = obs.wait_for(lambda m: m.vy_mps > 0.5, timeout=5)
    assert o.source == "scan" and len(o.cov) == 16 and abs(o.x_m - 9.0) < 0.25 and abs(o.vx_mps) < 0.4
    assert {m.obstacle_id for m in obs.messages} == {o.obstacle_id}  # one person, one id (walls are filtered)
    assert wait_until(lambda: harness.status("perception").counters.get("perception.expired", 0) >= 1, timeout=5)


def test_the_sim_source_sees_the_simulated_people_through_the_sensor_model(harness, tmp_path):  # noqa: ANN001
    harness.start("perception", env={"HUMANAV_MAPS__ACTIVE": map_file(tmp_path), "HUMANAV_PERCEPTION__DROPOUT": "0.0"})
    obs = harness.collect(harness.keys.obstacles, DynamicObstacle)
    wait_subscribed(harness, harness.keys.sim_pedestrians, harness.keys.sim_person, harness.keys.pose)
    import time

    for k in range(40):
        harness.publish(harness.keys.sim_person, PersonState(seq=k, profile="diligent", x_m=3.0, y_m=2.5, theta_rad=0.0,
                                                             speed_mps=0.0))  # fmt: skip
        harness.publish(harness.keys.pose, Pose(seq=k, x_m=3.0, y_m=2.5, theta_rad=0.0))
        harness.publish(harness.keys.sim_pedestrians, SimPedestrians(
            seq=k, ids=["ahead", "behind"], x_m=[6.0, -3.0], y_m=[2.5, 2.5], vx_mps=[0.0, 0.0], vy_mps=[0.0, 0.0],
            radius_m=[0.25, 0.25]))  # fmt: skip
        time.sleep(0.05)
    o = obs.wait_for(timeout=5)
    assert o.source == "sim" and math.hypot(o.x_m - 6.0, o.y_m - 2.5) < 0.2
    assert {m.obstacle_id for m in obs.messages} == {o.obstacle_id}  # the one behind the sensor is not seen


def test_bad_scans_are_rejected_counted_and_give_no_obstacle(harness, tmp_path):  # noqa: ANN001
    import msgpack

    harness.start("perception", env={"HUMANAV_PERCEPTION__SOURCE": "scan", "HUMANAV_MAPS__ACTIVE": map_file(tmp_path),
                                     "HUMANAV_BUS__STATUS_PERIOD_S": "0.2"})  # fmt: skip
    obs = harness.collect(harness.keys.obstacles, DynamicObstacle)
    wait_subscribed(harness, harness.keys.scan)
    base = {"schema": 1, "robot_id": "walker1", "stamp_s": 1.0, "seq": 1, "angles_rad": [0.0, 0.1], "ranges_m": [1.0, 1.0]}
    bad = [b"\x00garbage", msgpack.packb({**base, "ranges_m": [float("nan"), 1.0]}), msgpack.packb({**base, "ranges_m": [1.0]}),
           msgpack.packb({**base, "angles_rad": [0.0] * 9000, "ranges_m": [1.0] * 9000}),
           msgpack.packb({**base, "ranges_m": [-1.0, 1.0]}), msgpack.packb({**base, "robot_id": "walker2"})]  # fmt: skip
    for p in bad:
        harness.publish_raw(harness.keys.scan, p)
    ok = wait_until(lambda: harness.status("perception").counters.get("rejected.scan", 0) >= len(bad), timeout=10)
    assert ok, harness.status("perception").counters
    # an absurd but well-formed scan (1000 m returns, no pose yet): nothing to track
    harness.publish(harness.keys.scan, LaserScan(seq=2, angles_rad=[0.0, 0.01, 0.02], ranges_m=[999.0] * 3, range_max_m=1000.0))
    st = harness.status("perception", pred=lambda m: m.uptime_s > 1.0)
    assert st.state == "running" and harness.child("perception").alive() and obs.messages == []
