"""The motor bridge's tick in process: the control chain's inputs first, the rest once the answering command is in."""

from __future__ import annotations

import threading
import time
from typing import Any

from services.base import in_process
from services.motor_bridge import MotorBridge
from shared.bus.keys import Keys
from shared.bus.local import LocalBus
from shared.bus.messages import SteeringCommand
from shared.settings import Settings
from tests.factories import wait_until

KEYS = Keys("walker1")


def _bridge(wait_s: float, **motor: Any) -> tuple[MotorBridge, LocalBus]:
    settings = Settings(motor={"driver": "null", "require_controller_heartbeat": False, "side_outputs_wait_s": wait_s,
                               **motor})  # fmt: skip
    return in_process(MotorBridge, settings)


def _command(seq: int, odom_seq: int) -> SteeringCommand:
    return SteeringCommand(seq=seq, torque_left_nm=1.0, torque_right_nm=1.0, mode="guiding", odom_seq=odom_seq)


def _tick_in_thread(b: MotorBridge) -> threading.Thread:
    t = threading.Thread(target=b.tick, args=(time.monotonic(),), daemon=True)
    t.start()
    return t


def test_the_rest_of_a_tick_waits_for_the_command_answering_its_odometry() -> None:
    b, bus = _bridge(wait_s=30.0)
    try:
        t = _tick_in_thread(b)
        wait_until(lambda: KEYS.wheels in bus.keys_out(), timeout=5)
        assert bus.keys_out() == [KEYS.odometry, KEYS.wheels]
        b.on_command(_command(1, odom_seq=-5))  # answers an older odometry: the tick keeps waiting
        t.join(0.3)
        assert t.is_alive() and KEYS.motor_state not in bus.keys_out()
        b.on_command(_command(2, odom_seq=0))  # the answer to this tick's odometry (seq 0)
        t.join(10)
        assert not t.is_alive()
        assert bus.keys_out() == [KEYS.odometry, KEYS.wheels, KEYS.motor_state]
        state = bus.out[-1][1]
        assert state.cmd_latency_ms >= 0 and state.matched_total == 1  # this tick's own latency, not the next one's
    finally:
        b.teardown()


def test_without_a_command_the_rest_goes_out_after_the_wait() -> None:
    b, bus = _bridge(wait_s=0.05)
    try:
        b.tick(time.monotonic())
        assert bus.keys_out() == [KEYS.odometry, KEYS.wheels, KEYS.motor_state]
        assert bus.out[-1][1].cmd_latency_ms == -1.0 and bus.out[-1][1].state == "idle"
    finally:
        b.teardown()


def test_a_zero_wait_publishes_everything_at_once_in_the_same_order() -> None:
    b, bus = _bridge(wait_s=0.0)
    try:
        for _ in range(3):
            b.tick(time.monotonic())
        assert bus.keys_out() == [KEYS.odometry, KEYS.wheels, KEYS.motor_state] * 3
        assert [m.seq for k, m in bus.out if k == KEYS.odometry] == [0, 1, 2]
    finally:
        b.teardown()


def test_a_state_sent_after_the_watchdog_zeroed_the_torque_says_so() -> None:
    b, bus = _bridge(wait_s=30.0, watchdog_s=0.05)
    try:
        b.on_command(_command(1, odom_seq=-5))  # fresh, so the tick applies it; it answers no odometry of this tick
        t = _tick_in_thread(b)
        wait_until(lambda: KEYS.motor_state in bus.keys_out(), timeout=5)  # the watchdog's own state, mid-wait
        assert b.applied == (0.0, 0.0) and t.is_alive()
        b.on_command(_command(2, odom_seq=0))
        t.join(10)
        states = [m for k, m in bus.out if k == KEYS.motor_state]
        assert len(states) == 2
        assert all(m.state == "stale" and m.applied_left_nm == 0.0 and m.applied_right_nm == 0.0 for m in states)
    finally:
        b.teardown()
