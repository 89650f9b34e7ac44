"""Foundation through real processes: router + services on loopback via the harness."""

import json
import os
import signal
import subprocess
import sys

import psutil
import pytest

from shared.bus.messages import SimEvent
from shared.bus.session import config_endpoints, is_loopback_endpoint, make_config
from tests.factories import wait_until

pytestmark = [pytest.mark.integration, pytest.mark.slow]

ECHO = "tests.helpers:Echo"


def _ps_env(h):
    return {**os.environ, "HUMANAV_BUS__CONNECT": json.dumps([h.endpoint])}


def test_typed_messages_through_router_and_garbage_is_counted(harness):
    harness.start("echo", target=ECHO)
    echoed = harness.collect(harness.keys.sim_event + "/echo", SimEvent)

    def probe_came_back() -> bool:  # the round trip harness → echo → harness is up (the probe is resent until)
        harness.publish(harness.keys.sim_event, SimEvent(kind="start", detail="probe"))
        return any(m.detail == "probe" for m in echoed.messages)

    assert wait_until(probe_came_back, timeout=10, period=0.05)
    harness.publish(harness.keys.sim_event, SimEvent(kind="start", detail="one"))
    assert echoed.wait_for(lambda m: m.detail == "one", timeout=5).kind == "start"
    # garbage and wrong-shape payloads are counted and dropped, the subscriber keeps working
    harness.publish_raw(harness.keys.sim_event, b"\xc1garbage")
    harness.publish_raw(harness.keys.sim_event, b"\x93\x01\x02\x03")
    harness.publish(harness.keys.sim_event, SimEvent(robot_id="walker9", kind="start", detail="other robot"))
    harness.publish(harness.keys.sim_event, SimEvent(kind="stop", detail="two"))
    assert echoed.wait_for(lambda m: m.detail == "two", timeout=5).kind == "stop"
    st = harness.status("echo", pred=lambda s: s.counters.get("rejected.sim/event", 0) >= 3, timeout=5)
    assert st.counters["received.sim/event"] >= 2
    assert harness.child("echo").alive()
    assert all(m.detail != "other robot" for m in echoed.messages)


def test_a_sigkilled_service_disappears_from_ps(harness):
    harness.start("echo", target=ECHO)
    assert "echo" in live_services_at(harness)
    harness.stack.signal("echo", signal.SIGKILL)
    assert wait_until(lambda: "echo" not in live_services_at(harness, timeout=0.2), timeout=15), "killed service still listed"
    out = subprocess.run([sys.executable, "-m", "services.cli", "ps", "--json"], env=_ps_env(harness),
                         capture_output=True, text=True, timeout=30)  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert "echo" not in json.loads(out.stdout.strip().splitlines()[-1])


def live_services_at(h, timeout=0.3):
    return [h.keys.service_from_alive(k) for k in h.bus.alive(timeout=timeout)]


def test_ps_lists_running_services(harness):
    harness.start("echo", target=ECHO)
    out = subprocess.run([sys.executable, "-m", "services.cli", "ps"], env=_ps_env(harness),
                         capture_output=True, text=True, timeout=30)  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert "echo" in out.stdout and "router" in out.stdout


def test_a_service_with_subscribers_exits_cleanly_on_sigterm(harness):
    harness.start("echo", target=ECHO)
    harness.start("motor-bridge", env={"HUMANAV_MOTOR__DRIVER": "null"})
    for name in ("echo", "motor-bridge"):
        c = harness.child(name)
        c.proc.terminate()
        c.proc.wait(timeout=30)  # a hang (an unclosed zenoh session) fails here
        assert c.proc.returncode == 0, f"{name} exited with {c.proc.returncode}"


def test_no_socket_binds_a_non_loopback_address(harness):
    harness.start("echo", target=ECHO)
    for ep_list in config_endpoints(make_config(harness.bus_settings())).values():
        assert all(is_loopback_endpoint(e) for e in ep_list)
    assert is_loopback_endpoint(harness.endpoint)
    for c in harness.stack.children.values():
        for conn in psutil.Process(c.pid).net_connections(kind="inet"):
            assert conn.laddr.ip in ("127.0.0.1", "::1"), f"{c.name} bound {conn.laddr}"
