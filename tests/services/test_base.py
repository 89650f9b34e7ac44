"""services/base.py (run_service) and the router with ``bus.realtime``: every process on SCHED_FIFO, its session's
threads too, or a line that says why not."""

from __future__ import annotations

import os

import pytest

from services.launcher import Stack


def _policies(pid: int) -> set[int]:
    """The scheduling policy of every thread of ``pid``."""
    return {os.sched_getscheduler(int(tid)) for tid in os.listdir(f"/proc/{pid}/task")}


@pytest.mark.integration
@pytest.mark.slow  # a router and a service
@pytest.mark.parametrize("on", [True, False])
def test_bus_realtime_runs_the_router_and_a_service_on_sched_fifo(on: bool, realtime_permitted: bool):
    with Stack(env={"HUMANAV_BUS__REALTIME": str(on).lower(), "HUMANAV_MOTOR__DRIVER": "null",
                    "HUMANAV_LOG_LEVEL": "INFO"}) as st:  # fmt: skip
        router = st.start_router()
        st.wait_alive(["router"], timeout=30)
        bridge = st.start_service("motor-bridge")
        st.wait_alive(["motor-bridge"], timeout=60)
        want = {os.SCHED_FIFO} if on and realtime_permitted else {os.SCHED_OTHER}
        assert _policies(router.pid) == want and _policies(bridge.pid) == want
        if on and want == {os.SCHED_OTHER}:  # not permitted here: each said so
            assert "cannot run real-time" in router.log_tail(60) and "cannot run real-time" in bridge.log_tail(60)
