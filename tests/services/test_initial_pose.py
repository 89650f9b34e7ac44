"""Start from nothing: an InitialPose on ``pose/initial`` (localiser: EKF reset, new epoch; reconstructor:
path restarted); bad ones from the bus are rejected and counted, never taken."""

from __future__ import annotations

import time

import msgpack
import pytest

from services.harness import HarnessTimeout
from shared.bus.messages import InitialPose, PathWindow, Pose, ServiceStatus, encode
from shared.guidance.localisation import EKFParams, MarkerEKF
from shared.maps.loading import load_map
from tests.factories import wait_subscribed, wait_until

NULL = {"HUMANAV_MOTOR__DRIVER": "null", "HUMANAV_MAPS__ACTIVE": "cross"}


def test_ekf_init_takes_both_sigmas():
    ekf = MarkerEKF(EKFParams(), {})
    ekf.init(1.0, 2.0, 0.5, sigma=0.1, sigma_theta=0.3)
    assert ekf.initialised and ekf.pose == (1.0, 2.0, 0.5)
    assert ekf.P[0, 0] == pytest.approx(0.01) and ekf.P[2, 2] == pytest.approx(0.09)
    ekf.init(0.0, 0.0, 0.0, sigma=0.1)  # the old default: heading twice the position's
    assert ekf.P[2, 2] == pytest.approx(0.04)


def test_position_problem_names_wall_and_outside():
    cross = load_map("cross")
    assert cross.position_problem(2.0, 10.0) is None
    assert "obstacle" in cross.position_problem(4.0, 4.0)
    assert "outside" in cross.position_problem(25.0, 10.0)


@pytest.mark.integration
def test_localiser_takes_a_good_initial_pose_and_rejects_bad_ones(harness):
    harness.start("motor-bridge", "localiser", env=NULL)
    poses = harness.collect(harness.keys.pose, Pose)
    wait_subscribed(harness, harness.keys.initial_pose)
    harness.status("localiser", pred=lambda s: s.counters.get("waiting_for_fix", 0) > 10)  # odometry flows
    assert poses.messages == []  # … but no pose on a map without markers
    good_hash = load_map("cross").content_hash()
    now = time.time()
    bad = [
        InitialPose(x_m=4.0, y_m=4.0, theta_rad=0.0),  # in a wall
        InitialPose(x_m=50.0, y_m=10.0, theta_rad=0.0),  # outside the map
        InitialPose(x_m=2.0, y_m=10.0, theta_rad=0.0, map_hash="0" * 64),  # another map
        InitialPose(x_m=2.0, y_m=10.0, theta_rad=0.0, stamp_s=now - 60),  # old (a replay)
        InitialPose(x_m=2.0, y_m=10.0, theta_rad=0.0, stamp_s=now + 60),  # from the future
        InitialPose(robot_id="walker9", x_m=2.0, y_m=10.0, theta_rad=0.0),  # another robot
    ]
    for m in bad:
        harness.publish(harness.keys.initial_pose, m)
    raw = msgpack.unpackb(encode(InitialPose(x_m=2.0, y_m=10.0, theta_rad=0.0)))
    harness.publish_raw(harness.keys.initial_pose, msgpack.packb({**raw, "x_m": float("nan")}))
    harness.publish_raw(harness.keys.initial_pose, b"\xc1 not msgpack")
    statuses = harness.collect(harness.keys.status("localiser"), ServiceStatus)
    try:
        st = statuses.wait_for(lambda s: s.counters.get("rejected.pose/initial", 0) >= len(bad) + 2, timeout=10)
    except HarnessTimeout:
        last = statuses.messages[-1].counters if statuses.messages else None
        raise AssertionError(f"not every bad initial pose counted: {last}") from None
    c = st.counters
    assert c.get("initial_pose.rejected.position") == 2 and c.get("initial_pose.rejected.map") == 1
    assert c.get("initial_pose.rejected.old") == 1 and c.get("initial_pose.rejected.future") == 1
    assert "initial_pose.accepted" not in c and st.info["initialised"] == "False"
    assert poses.messages == [] and harness.child("localiser").alive()
    # a good one (the robot's map, fresh, in free space) is taken: poses from there, epoch 1
    harness.publish(harness.keys.initial_pose, InitialPose(x_m=2.0, y_m=10.0, theta_rad=0.3, map_hash=good_hash))
    p = poses.wait_for(timeout=10)
    assert (p.x_m, p.y_m, p.theta_rad, p.epoch) == (pytest.approx(2.0), pytest.approx(10.0), pytest.approx(0.3), 1)
    assert p.cov[0] == pytest.approx(0.01)  # sigma 0.1 m (the message's default)
    harness.publish(harness.keys.initial_pose, InitialPose(x_m=10.0, y_m=2.0, theta_rad=1.57))
    p2 = poses.wait_for(lambda q: q.epoch == 2, timeout=10)
    assert p2.x_m == pytest.approx(10.0) and p2.y_m == pytest.approx(2.0)


@pytest.mark.integration
def test_reconstructor_restarts_its_path_on_a_new_epoch(harness):
    harness.start("reconstructor")
    windows = harness.collect(harness.keys.window, PathWindow)
    wait_subscribed(harness, harness.keys.pose)
    seq = 0

    def walk(x0: float, epoch: int, n: int) -> None:
        nonlocal seq
        for i in range(n):
            harness.publish(harness.keys.pose, Pose(seq=seq, x_m=x0 + 0.05 * i, y_m=10.0, theta_rad=0.0, epoch=epoch))
            seq += 1
            time.sleep(0.005)

    walk(2.0, 0, 60)  # 3 m: windows flow
    assert wait_until(lambda: len(windows.messages) > 5, timeout=10)
    walk(2.3, 1, 5)  # 0.3 m further on (no jump), but the localiser was reset: a new path
    st = harness.status("reconstructor", pred=lambda s: s.counters.get("resets.initial_pose", 0) == 1, timeout=10)
    assert "resets.jump" not in st.counters
