"""Fault injection during a simulated mission (services.reliability.faults.MissionRun): each online service
faulted once (SIGKILL, SIGSTOP 2 s + SIGCONT, or restart), the motor bridge killed, and a router
restart; every fault must bring the applied torque to zero and guidance must come back by itself.
The timings are benchmarks (``humanav bench faults --json``); these tests check the behaviour.

One stack for the module (≈ 1.5 min): the faults run in order on the same mission.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import pytest

from services.harness import Harness
from services.reliability.faults import FaultResult, MissionRun, fault_summary

pytestmark = [pytest.mark.integration, pytest.mark.slow]


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Iterator[MissionRun]:
    logs = tmp_path_factory.mktemp("fault-logs")
    with Harness(env={"HUMANAV_LOG_LEVEL": "WARNING"}, log_dir=logs) as h:
        yield MissionRun(h).open()


def _check(r: FaultResult, *, zero: bool = True) -> None:
    if zero:
        assert r.zero_torque_ms is not None, f"{r.service}:{r.fault}: the applied torque never went to zero"
        assert r.held_zero, f"{r.service}:{r.fault}: guidance torque applied again before the restart / SIGCONT"
    assert r.recover_s is not None, f"{r.service}:{r.fault}: guidance never came back"


def test_controller_sigkill_zeroes_torque_and_restart_guides_again(run: MissionRun) -> None:
    _check(run.inject("controller", "sigkill"))


def test_controller_sigstop_zeroes_torque_until_sigcont(run: MissionRun) -> None:
    r = run.inject("controller", "sigstop", hold_s=2.0)
    _check(r)
    assert r.zero_torque_ms < 2000  # zero long before SIGCONT: the watchdog, not the resumed controller


def test_localiser_sigstop_zeroes_torque(run: MissionRun) -> None:
    _check(run.inject("localiser", "sigstop", hold_s=2.0))


def test_reconstructor_restart_degrades_then_recovers(run: MissionRun) -> None:
    _check(run.inject("reconstructor", "restart"))


def test_classifier_sigkill_degrades_then_recovers(run: MissionRun) -> None:
    _check(run.inject("classifier", "sigkill"))


def test_motor_bridge_sigkill_restarts_idle_then_guides(run: MissionRun) -> None:
    r = run.inject("motor-bridge", "sigkill")
    _check(r, zero=False)
    assert "first state after restart: zero torque" in r.note


def test_router_restart_every_service_reconnects(run: MissionRun) -> None:
    out = run.router_restart()
    assert out["router_tokens_back_s"] is not None, "liveliness tokens did not all come back"
    assert out["router_restart_recover_s"] is not None, "no guidance after the router restart"
    assert out["router_outage_bridge_stale_ticks"], "the bridge did not zero the torque during the outage"


def test_no_bad_command_applied_and_nothing_crashed(run: MissionRun) -> None:
    assert run.states_seen > 500
    assert run.bad_commands_applied() == 0, run.bad_examples
    assert run.crashed() == []
    summ = fault_summary(run.results)
    assert set(summ["zero_torque_ms"]) >= {"controller:sigkill", "localiser:sigstop", "classifier:sigkill"}


# ---------------------------------------------------------------------- no processes
def test_fault_summary_reports_the_worst_trial() -> None:
    rs = [FaultResult("controller", "sigkill", 20.0, 1.0), FaultResult("controller", "sigkill", 90.0, 0.5),
          FaultResult("motor-bridge", "sigstop", None, 3.0, note="n/a")]  # fmt: skip
    s = fault_summary(rs)
    assert s["zero_torque_ms"] == {"controller:sigkill": 90.0, "motor-bridge:sigstop": None}
    assert s["recover_s"]["controller:sigkill"] == 1.0
    assert s["notes"] == {"motor-bridge:sigstop": "n/a"}


def test_bad_command_check_counts_out_of_limit_and_non_finite() -> None:
    class FakeState:
        def __init__(self, tl: float, tr: float) -> None:
            self.applied_left_nm, self.applied_right_nm, self.seq, self.state, self.stamp_s = tl, tr, 1, "ok", 0.0

    class Obj:
        pass

    r = MissionRun.__new__(MissionRun)
    r.limit, r.bad, r.bad_examples, r.states_seen = 8.0, 0, [], 0
    from services.reliability.faults import Track

    r.motor = Track()
    for tl, tr in ((1.0, -1.0), (8.0, -8.0), (8.5, 0.0), (math.nan, 0.0), (0.0, -math.inf)):
        r._on_state(FakeState(tl, tr))
    assert r.bad == 3 and r.states_seen == 5
    del Obj
