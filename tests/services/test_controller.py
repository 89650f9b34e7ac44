"""Controller in isolation: real process through the harness, inputs published by the test."""


import pytest

from shared.bus.messages import (
    ControllerDiagnostics,
    DynamicObstacle,
    MissionCancel,
    SteeringCommand,
)
from tests.factories import Feeder, corridor_map_file, corridor_mission_on, steps_after, wait_subscribed
from tests.factories import corridor_mission as straight_mission

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def start(h, **env):
    base = {"HUMANAV_CONTROLLER__DISENGAGE_S": "1.5", "HUMANAV_CONTROLLER__OPPOSITION_TIME_S": "0.3"}
    h.start("controller", env={**base, **env})
    cmds = h.collect(h.keys.steering, SteeringCommand)
    diags = h.collect(h.keys.controller_diag, ControllerDiagnostics)
    cmds.wait_for(timeout=5)  # idle commands (5 Hz) reach the collectors
    diags.wait_for(timeout=5)
    wait_subscribed(h, h.keys.mission, h.keys.mission_cancel, h.keys.obstacles, h.keys.pose, h.keys.wheels, h.keys.confidence)
    return cmds, diags


def steps(seconds):
    """Controller steps in ``seconds`` of feeding: it steps on every pose, and the Feeder sends 50 a second."""
    return int(round(50 * seconds))


def settle(coll, pred, timeout=5.0):
    n = len(coll.messages)
    return coll.wait_for(pred, timeout=timeout, since=n)


def test_idle_without_mission_then_compliant_walking_gets_near_zero_torque(harness):
    cmds, diags = start(harness)
    with Feeder(harness, theta=0.0, p_straight=0.97):
        c = settle(cmds, lambda m: True)
        assert c.mode == "idle" and c.torque_left_nm == 0.0
        harness.publish(harness.keys.mission, straight_mission())
        d = settle(diags, lambda m: m.mode == "guiding")
        d = steps_after(diags, d, steps(0.3), lambda m: m.mode == "guiding")
        assert d.ref_class == "straight" and abs(d.lambda_ - 0.03) < 1e-6
        assert abs(d.torque_left_nm) < 0.2 and abs(d.torque_right_nm) < 0.2


def test_unlike_reference_gets_torque_towards_it(harness):
    cmds, diags = start(harness)
    harness.publish(harness.keys.mission, straight_mission())
    with Feeder(harness, theta=-0.5, p_straight=0.1):  # heading right of the reference, unconfident
        d = settle(diags, lambda m: m.mode == "guiding")
        d = steps_after(diags, d, steps(0.3), lambda m: m.mode == "guiding")
        assert d.lambda_ > 0.85
        assert d.torque_left_nm > 2.0 and d.torque_right_nm > 2.0  # turn left, towards θ* = 0
    # the same error with a confident classifier is corrected more gently
    with Feeder(harness, theta=-0.5, p_straight=0.95):
        d2 = settle(diags, lambda m: m.mode == "guiding" and m.lambda_ < 0.1)
        d2 = steps_after(diags, d2, steps(0.3), lambda m: m.mode == "guiding" and m.lambda_ < 0.1)
        assert 0 < d2.torque_left_nm < d.torque_left_nm


@pytest.mark.parametrize(
    ("accept_modes", "turning", "left_heading", "want_lambda"),
    [("true", "false", 0.0, 0.4), ("true", "false", 1.2, 0.8), ("false", "false", 0.0, 0.8), ("true", "true", 1.2, 0.0)],
)
def test_epsilon_sums_the_accepted_modes_matching_the_walkers_heading(harness, accept_modes, turning, left_heading,
                                                                      want_lambda):  # fmt: skip
    """A cell whose goal-directed modes are (straight, 0) and (left, θ_l): a walker heading 0 has
    ε = p_left + p_straight when θ_l is near 0 (λ = p_right), ε = p_straight when the left mode
    heads elsewhere; with accept_modes off only the reference class counts; with accept_turning a gentle turn
    either way keeps the heading goal-directed (straight, 0), so every class is accepted (λ = 0)."""
    cmds, diags = start(harness, HUMANAV_CONTROLLER__ACCEPT_MODES=accept_modes, HUMANAV_CONTROLLER__ACCEPT_TURNING=turning)
    harness.publish(harness.keys.mission, straight_mission(accepted=(("straight", 0.0), ("left", left_heading))))
    with Feeder(harness, theta=0.0, p_straight=0.2):  # p_left = p_right = 0.4
        d = settle(diags, lambda m: m.mode == "guiding")
        d = steps_after(diags, d, steps(0.3), lambda m: m.mode == "guiding")
        assert abs(d.lambda_ - want_lambda) < 1e-6, (accept_modes, left_heading, d.lambda_, d.epsilon)


def test_opposition_disengages_then_reengages(harness):
    cmds, diags = start(harness)
    harness.publish(harness.keys.mission, straight_mission())
    with Feeder(harness, theta=-0.5, p_straight=0.1, effort=-5.0) as f:  # pushes against the left turn
        first = settle(diags, lambda m: m.mode == "disengaged", timeout=5)
        c = settle(cmds, lambda m: m.mode == "disengaged")
        assert c.torque_left_nm == 0.0 and c.torque_right_nm == 0.0
        f.effort = 0.0
        back = settle(diags, lambda m: m.mode == "guiding" and m.seq > first.seq, timeout=10)
        # the controller's own stamps: it stayed disengaged for disengage_s (1.5 s here), whatever the machine's load
        assert back.stamp_s - first.stamp_s >= 1.5 - 0.05


def test_no_disengagement_inside_a_danger_zone(harness):
    cmds, diags = start(harness)
    ring = [[0.0, 0.0], [10.0, 0.0], [10.0, 5.0], [0.0, 5.0], [0.0, 0.0]]
    harness.publish(harness.keys.mission, straight_mission(danger=[ring]))
    with Feeder(harness, theta=-0.5, p_straight=0.1, effort=-5.0):
        d = settle(diags, lambda m: True)
        d = steps_after(diags, d, steps(1.5))  # far longer than opposition_time_s
        assert d.in_danger_zone and d.mode == "guiding"
        assert all(m.mode != "disengaged" for m in diags.messages)


def test_no_confidence_is_degraded_with_zero_torque(harness):
    cmds, diags = start(harness)
    harness.publish(harness.keys.mission, straight_mission())
    with Feeder(harness, theta=-0.5, conf=False):
        d = settle(diags, lambda m: m.mode == "degraded" and "confidence" in m.reason, timeout=3)
        assert d.torque_left_nm == 0.0 and d.torque_right_nm == 0.0
        steps_after(diags, d, steps(0.5))
        assert all(m.mode != "guiding" for m in diags.messages)


def test_goal_change_has_no_torque_jump_and_cancel_goes_idle(harness):
    cmds, diags = start(harness, HUMANAV_CONTROLLER__GOAL_BLEND_S="1.0")
    harness.publish(harness.keys.mission, straight_mission("m1"))
    with Feeder(harness, theta=-0.5, p_straight=0.1):
        g = settle(diags, lambda m: m.mode == "guiding" and m.mission_id == "m1")
        before = steps_after(cmds, g, steps(0.3), lambda m: m.mission_id == "m1").torque_left_nm
        m2 = straight_mission("m2")
        cells = [c.model_copy(update={"theta_rad": -0.5}) for c in m2.cells]  # new reference = current heading
        harness.publish(harness.keys.mission, m2.model_copy(update={"cells": cells}))
        first = settle(cmds, lambda m: m.mission_id == "m2")
        assert abs(first.torque_left_nm - before) < 0.5 * abs(before) + 0.1  # blended, no jump
        after = steps_after(cmds, first, steps(1.3), lambda m: m.mission_id == "m2")
        assert abs(after.torque_left_nm) < 0.5 * abs(before)
        harness.publish(harness.keys.mission_cancel, MissionCancel(mission_id="m2"))
        settle(cmds, lambda m: m.mode == "idle" and m.mission_id is None)


def test_dynamic_obstacle_gives_a_wall_checked_detour_reference_then_expires(harness, tmp_path):
    path, fmap = corridor_map_file(tmp_path)  # the controller's map: the mission's (same hash)
    cmds, diags = start(harness, HUMANAV_MAPS__ACTIVE=path)
    harness.publish(harness.keys.mission, corridor_mission_on(fmap))
    with Feeder(harness, theta=0.0, p_straight=0.9, x=3.5) as f:
        settle(diags, lambda m: m.mode == "guiding")
        harness.publish(harness.keys.obstacles, DynamicObstacle(obstacle_id="o1", x_m=7.5, y_m=2.5, radius_m=0.3, ttl_s=1.5))
        d = settle(diags, lambda m: m.detour_id == "o1", timeout=3)
        assert d.mode == "guiding" and d.obstacles == 1 and abs(d.obstacle_distance_m - 4.0) < 0.01
        f.x = 5.5  # on the detour, which swerves there: its heading is the reference
        d = settle(diags, lambda m: abs(m.theta_ref_rad) > 0.1, timeout=3)
        assert d.detour_id == "o1"
        settle(diags, lambda m: m.obstacles == 0 and m.detour_id is None and abs(m.theta_ref_rad) < 1e-6, timeout=4)


def test_no_safe_detour_is_blocked_and_absurd_obstacles_are_counted_and_move_nothing(harness, tmp_path):
    import msgpack

    from shared.bus.messages import ServiceStatus

    path, fmap = corridor_map_file(tmp_path, 1.3, 3.7)  # too narrow to pass anybody
    cmds, diags = start(harness, HUMANAV_MAPS__ACTIVE=path, HUMANAV_BUS__STATUS_PERIOD_S="0.2")
    status = harness.collect(harness.keys.status("controller"), ServiceStatus)
    harness.publish(harness.keys.mission, corridor_mission_on(fmap))
    with Feeder(harness, theta=-0.4, p_straight=0.1, x=3.0):
        g = settle(diags, lambda m: m.mode == "guiding" and abs(m.torque_left_nm) > 1.0)
        base = {"schema": 1, "robot_id": "walker1", "obstacle_id": "x", "x_m": 1.0, "y_m": 2.5, "radius_m": 0.3}
        import time

        bad = [msgpack.packb({**base, "stamp_s": time.time(), "x_m": float("nan")}),
               msgpack.packb({**base, "stamp_s": time.time(), "vx_mps": 1e6}), b"\x93garbage"]  # fmt: skip
        for p in bad:
            harness.publish_raw(harness.keys.obstacles, p)
        harness.publish(harness.keys.obstacles, DynamicObstacle(obstacle_id="far", x_m=10_000.0, y_m=2.5, radius_m=0.3))
        harness.publish(harness.keys.obstacles, DynamicObstacle(obstacle_id="old", x_m=5.0, y_m=2.5, radius_m=0.3,
                                                                stamp_s=time.time() - 5.0))  # fmt: skip
        for i in range(1000):  # a burst, none in the way (10–12 m beside the route)
            harness.publish(harness.keys.obstacles, DynamicObstacle(obstacle_id=f"o{i}", x_m=3.0 + i % 5, y_m=12.5 + i % 3,
                                                                    radius_m=0.3))  # fmt: skip

        def counted(m: ServiceStatus) -> bool:
            c = m.counters
            return (c.get("rejected.obstacles", 0) >= 3 and c.get("rejected.obstacles.far", 0) >= 1
                    and c.get("rejected.obstacles.stale", 0) >= 1 and c.get("obstacles.accepted", 0) >= 32)  # fmt: skip

        st = status.wait_for(counted, timeout=15)
        while True:  # until the burst is through: two statuses in a row with the same count
            nxt = status.wait_for(lambda m, s0=st: m.stamp_s > s0.stamp_s, timeout=5)
            if nxt.counters.get("received.obstacles") == st.counters.get("received.obstacles"):
                break
            st = nxt
        c = st.counters
        outcomes = sum(c.get(k, 0) for k in ("obstacles.accepted", "obstacles.evicted", "rejected.obstacles.cap",
                                             "rejected.obstacles.far", "rejected.obstacles.stale"))  # fmt: skip
        assert outcomes == c["received.obstacles"] > 500  # every one that arrived was kept or refused, and counted
        d = steps_after(diags, g, steps(0.3))
        assert d.mode == "guiding" and d.obstacles <= 32 and d.detour_id is None  # out of the way: guidance as before
        assert abs(d.torque_left_nm - g.torque_left_nm) < 0.5
        # one in the way, no room to pass it: blocked, zero torque, and why
        harness.publish(harness.keys.obstacles, DynamicObstacle(obstacle_id="p1", x_m=4.6, y_m=2.5, radius_m=0.3, ttl_s=1.0))
        b = settle(diags, lambda m: m.mode == "blocked", timeout=3)
        assert b.reason.startswith("no safe detour around p1") and (b.torque_left_nm, b.torque_right_nm) == (0.0, 0.0)
        c = settle(cmds, lambda m: m.mode == "blocked")
        assert (c.torque_left_nm, c.torque_right_nm) == (0.0, 0.0)
        settle(diags, lambda m: m.mode == "guiding", timeout=4)  # gone: guiding again
    assert harness.child("controller").alive()


def test_the_later_copy_of_a_pose_is_skipped_a_newer_pose_on_pose_is_taken() -> None:
    import time

    from services.base import in_process
    from services.controller import Controller
    from shared.bus.messages import Pose
    from shared.settings import Settings

    c, bus = in_process(Controller, Settings(maps={"active": "cross"}))
    k = c.keys
    p = Pose(seq=1, x_m=3.0, y_m=2.5, theta_rad=0.0, v_mps=0.6, odom_seq=1)
    bus.deliver(k.control_pose, p)
    assert bus.keys_out().count(k.steering) == 1 and c.inputs.pose is p
    bus.deliver(k.pose, p)  # the localiser's public copy of the same pose: no second step
    assert bus.keys_out().count(k.steering) == 1 and c.counters.get("pose.copies") == 1
    newer = Pose(seq=2, x_m=3.1, y_m=2.5, theta_rad=0.0, v_mps=0.6, odom_seq=2, stamp_s=p.stamp_s + 0.01)
    bus.deliver(k.pose, newer)  # from a tool that publishes only `pose`: taken like any other
    assert bus.keys_out().count(k.steering) == 2 and c.inputs.pose is newer
    old = Pose(seq=3, x_m=3.2, y_m=2.5, theta_rad=0.0, odom_seq=3, stamp_s=time.time() - 5.0)
    bus.deliver(k.control_pose, old)  # stale on the fast path too: never acted on
    assert bus.keys_out().count(k.steering) == 2 and c.counters.get("stale.pose") == 1
