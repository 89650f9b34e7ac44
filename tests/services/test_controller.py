"""Controller in isolation: real process through the harness, inputs published by the test."""


import pytest

from shared.bus.messages import (
    ControllerDiagnostics,
    DynamicObstacle,
    MissionCancel,
    SteeringCommand,
)

from tests.factories import Feeder, steps_after, wait_subscribed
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


def test_dynamic_obstacle_gives_a_detour_reference(harness):
    cmds, diags = start(harness)
    harness.publish(harness.keys.mission, straight_mission())
    with Feeder(harness, theta=0.0, p_straight=0.9, x=4.5):
        settle(diags, lambda m: m.mode == "guiding")
        harness.publish(harness.keys.obstacles, DynamicObstacle(obstacle_id="o1", x_m=6.5, y_m=2.5, radius_m=0.4, ttl_s=1.5))
        d = settle(diags, lambda m: abs(m.theta_ref_rad) > 0.1, timeout=3)  # swerving reference
        assert d.mode == "guiding"
        settle(diags, lambda m: abs(m.theta_ref_rad) < 1e-6, timeout=4)  # obstacle expired: back on the route
