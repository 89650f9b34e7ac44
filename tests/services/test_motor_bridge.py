"""Motor bridge through the harness: validation, saturation, watchdog, controller faults."""

import math
import signal
import time

import msgpack
import pytest

from shared.bus.messages import MotorState, SteeringCommand, encode
from tests.factories import Feeder, wait_subscribed, wait_until
from tests.factories import corridor_mission as straight_mission

pytestmark = [pytest.mark.integration, pytest.mark.slow]

NO_HB = {"HUMANAV_MOTOR__DRIVER": "null", "HUMANAV_MOTOR__REQUIRE_CONTROLLER_HEARTBEAT": "false"}


def ready(h, states):
    """Motor states reach the collector and the bridge's steering subscription reaches the harness."""
    states.wait_for(timeout=5)
    wait_subscribed(h, h.keys.steering)


class Commander:
    def __init__(self, h):
        self.h, self.seq = h, 0

    def send(self, tl, tr, **kw):
        self.seq += 1
        self.h.publish(self.h.keys.steering, SteeringCommand(seq=self.seq, torque_left_nm=tl, torque_right_nm=tr,
                                                             mode="guiding", **kw))  # fmt: skip


def test_accepts_saturates_and_times_out(harness):
    harness.start("motor-bridge", env=NO_HB)
    states = harness.collect(harness.keys.motor_state, MotorState)
    c = Commander(harness)
    ready(harness, states)
    for _ in range(10):
        c.send(3.0, 15.0)  # 15 N·m is accepted but saturated to the 8 N·m limit
        time.sleep(0.02)
    s = states.wait_for(lambda m: m.state == "ok", timeout=3)
    assert s.applied_left_nm == 3.0 and s.applied_right_nm == 8.0
    last_ok = states.messages[-1]
    stale = states.wait_for(lambda m: m.state == "stale" and m.applied_left_nm == 0.0, timeout=10, since=len(states.messages))
    assert stale.seq > last_ok.seq  # the watchdog zeroed it (how fast: humanav bench faults)


@pytest.mark.parametrize(
    "make, reason",
    [
        (lambda c: c.send(25.0, 0.0), "out_of_range"),
        (lambda c: c.send(1.0, 1.0, stamp_s=time.time() - 5.0), "old"),
        (lambda c: c.send(1.0, 1.0, stamp_s=time.time() + 60.0), "future"),
        (lambda c: c.send(1.0, 1.0, robot_id="walker2"), None),
    ],
)
def test_bad_commands_are_rejected_and_never_applied(harness, make, reason):
    harness.start("motor-bridge", env=NO_HB)
    states = harness.collect(harness.keys.motor_state, MotorState)
    c = Commander(harness)
    ready(harness, states)
    for _ in range(5):
        make(c)
        time.sleep(0.02)
    st = harness.status("motor-bridge", pred=lambda s: s.counters.get(
        f"rejected.steering.{reason}" if reason else "rejected.steering", 0) >= 5, timeout=5)  # fmt: skip
    assert st.counters.get("accepted.steering", 0) == 0
    assert all(m.applied_left_nm == 0.0 and m.applied_right_nm == 0.0 for m in states.messages)


def test_garbage_and_nan_payloads_are_counted(harness):
    harness.start("motor-bridge", env=NO_HB)
    states = harness.collect(harness.keys.motor_state, MotorState)
    good = msgpack.unpackb(encode(SteeringCommand(seq=1, torque_left_nm=1.0, torque_right_nm=1.0, mode="guiding")))
    ready(harness, states)
    for payload in [b"\xc1\xc1", msgpack.packb({**good, "torque_left_nm": math.nan}),
                    msgpack.packb({**good, "torque_left_nm": math.inf}), msgpack.packb([1, 2]), b"x" * 2_000_000]:  # fmt: skip
        harness.publish_raw(harness.keys.steering, payload)
    harness.status("motor-bridge", pred=lambda s: s.counters.get("rejected.steering", 0) >= 5, timeout=5)
    assert all(m.applied_left_nm == 0.0 for m in states.messages)
    assert harness.child("motor-bridge").alive()


def test_commands_without_a_live_controller_are_not_applied(harness):
    harness.start("motor-bridge", env={"HUMANAV_MOTOR__DRIVER": "null"})
    states = harness.collect(harness.keys.motor_state, MotorState)
    c = Commander(harness)
    ready(harness, states)
    for _ in range(20):
        c.send(2.0, 2.0)
        time.sleep(0.02)
    assert states.messages and all(m.applied_left_nm == 0.0 for m in states.messages)
    assert states.messages[-1].state == "stale"


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGSTOP])
def test_controller_fault_gives_zero_torque(harness, sig):
    harness.start("motor-bridge", env={"HUMANAV_MOTOR__DRIVER": "null"})
    harness.start("controller")
    states = harness.collect(harness.keys.motor_state, MotorState)
    harness.publish(harness.keys.mission, straight_mission())
    with Feeder(harness, theta=-0.5, p_straight=0.1):
        states.wait_for(lambda m: m.state == "ok" and abs(m.applied_left_nm) > 1.0, timeout=5)
        harness.stack.signal("controller", sig)
        n = len(states.messages)
        first = states.wait_for(lambda m: m.applied_left_nm == 0.0 and m.state == "stale", timeout=10, since=n)
        i = states.messages.index(first)  # how fast it zeroes is a benchmark (humanav bench faults), not a test
        wait_until(lambda: len(states.messages) - i > 10, timeout=5)
        after = states.messages[i:]
        assert len(after) > 10 and all(m.applied_left_nm == 0.0 for m in after)
        if sig == signal.SIGSTOP:
            harness.stack.signal("controller", signal.SIGCONT)
            states.wait_for(lambda m: m.state == "ok" and abs(m.applied_left_nm) > 1.0, timeout=5,
                            since=len(states.messages))  # fmt: skip
