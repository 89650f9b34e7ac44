"""services/base.py (run_service) and the router with ``bus.realtime``: the router and the control chain
(``bus.realtime_services``) on SCHED_FIFO, their sessions' threads too, or a line that says why not; every other
service on the default scheduler."""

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
def test_bus_realtime_runs_the_router_and_the_chain_on_sched_fifo_and_nothing_else(on: bool, realtime_permitted: bool):
    with Stack(env={"HUMANAV_BUS__REALTIME": str(on).lower(), "HUMANAV_MOTOR__DRIVER": "null",
                    "HUMANAV_PERCEPTION__SOURCE": "none", "HUMANAV_LOG_LEVEL": "INFO"}) as st:  # fmt: skip
        router = st.start_router()
        st.wait_alive(["router"], timeout=30)
        bridge = st.start_service("motor-bridge")
        other = st.start_service("perception")  # not in bus.realtime_services
        st.wait_alive(["motor-bridge", "perception"], timeout=60)
        want = {os.SCHED_FIFO} if on and realtime_permitted else {os.SCHED_OTHER}
        assert _policies(router.pid) == want and _policies(bridge.pid) == want
        assert _policies(other.pid) == {os.SCHED_OTHER} and "cannot run real-time" not in other.log_tail(60)
        if on and want == {os.SCHED_OTHER}:  # not permitted here: each said so
            assert "cannot run real-time" in router.log_tail(60) and "cannot run real-time" in bridge.log_tail(60)
