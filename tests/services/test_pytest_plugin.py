"""The harness as users get it (services/harness.py, services/pytest_plugin.py): errors that say what
happened, a service dying mid-test, replay into started services, the plugin in a project of its own."""

import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from services.harness import Harness, HarnessTimeout, ServiceDied, import_spec, settings_env
from services.motor_bridge.drivers import make_driver
from shared.bus.mcap_io import RecordingWriter
from shared.bus.messages import SimEvent, encode
from shared.settings import Settings
from tests.factories import wait_until
from tests.helpers import Echo


def test_settings_overrides_become_the_processes_environment():
    env = settings_env({"motor.watchdog_s": 0.2, "controller": {"trigger": "timer", "rate_hz": 50}, "motor.driver": "null"})
    assert env == {"HUMANAV_MOTOR__WATCHDOG_S": "0.2", "HUMANAV_CONTROLLER__TRIGGER": "timer",
                   "HUMANAV_CONTROLLER__RATE_HZ": "50", "HUMANAV_MOTOR__DRIVER": "null"}  # fmt: skip
    with pytest.raises(ValueError, match="section.field"):
        settings_env({"watchdog_s": 1})


def test_a_driver_or_service_of_ones_own_is_named_by_its_import_path():
    spec, root = import_spec(Echo)
    assert spec == "tests.helpers:Echo" and (root and os.path.isfile(os.path.join(root, "tests", "helpers.py")))

    class Local:
        pass

    with pytest.raises(ValueError, match="top level"):
        import_spec(Local)


def test_motor_driver_setting_imports_package_module_factory():
    d = make_driver(Settings(motor={"driver": "services.motor_bridge.drivers:NullDriver"}))
    assert d.name == "null"
    with pytest.raises(ValueError, match="cannot import it"):
        make_driver(Settings(motor={"driver": "no_such_module_x:Driver"}))
    with pytest.raises(ValueError, match="unknown motor driver 'nul'"):
        make_driver(Settings(motor={"driver": "nul"}))


def test_replay_keys_default_to_the_started_services_inputs():
    h = Harness()
    h.started = ["motor-bridge", "localiser"]
    assert h.input_topics() == ["steering", "heartbeat/controller", "odometry", "markers", "pose/initial"]


@pytest.mark.integration
def test_expect_timeout_names_key_model_count_and_last_message(harness):
    key = harness.keys.sim_event
    c = harness.collect(key, SimEvent)
    with pytest.raises(HarnessTimeout, match=r"no message within 0.2 s on key 'humanav/walker1/sim/event', model SimEvent: "
                                             r"0 message\(s\) arrived$"):
        c.wait_for(timeout=0.2)
    harness.publish(key, SimEvent(kind="start", detail="first"))
    harness.publish_raw(key, b"\xc1 not msgpack")
    assert wait_until(lambda: len(c) == 1 and c.undecodable == 1)
    with pytest.raises(HarnessTimeout) as exc:
        c.wait_for(lambda m: m.kind == "goal", timeout=0.2)
    text = str(exc.value)
    assert "matching the predicate" in text and "'humanav/walker1/sim/event', model SimEvent: 1 message(s) arrived" in text
    assert "1 more did not decode as SimEvent" in text and "last: SimEvent(" in text and "detail='first'" in text


@pytest.mark.integration
def test_a_service_that_dies_fails_the_next_expect_with_its_last_log_lines(harness):
    harness.start(Echo)
    os.kill(harness.child("echo").pid, signal.SIGKILL)  # not through the harness: an unexpected death
    with pytest.raises(ServiceDied, match=r"(?s)echo exited with code -9 during the test.*echo up \(pid"):
        harness.expect(harness.keys.sim_event + "/echo", SimEvent, timeout=20)
    harness.allowed_exits.add("echo")  # seen: the teardown need not fail the test again


@pytest.mark.integration
def test_replay_feeds_a_recording_into_started_services(harness, tmp_path):
    path = tmp_path / "incident.mcap"
    w = RecordingWriter(path)
    t0 = time.time_ns()
    for i in range(20):
        w.write(harness.keys.sim_event, encode(SimEvent(kind="start", detail=str(i))), t0 + i * 10**6, t0 + i * 10**6, i + 1)
    w.write(harness.keys.steering, b"never replayed", t0 + 21 * 10**6, t0, 1)
    w.close()
    harness.start(Echo)
    echoed = harness.collect(harness.keys.sim_event + "/echo", SimEvent)
    stats = harness.replay(path, ["sim/event"])
    assert stats.sent == 20
    # the replay is lossless (BLOCK): the service received all 20 (its own re-publication may shed some under load)
    harness.status("echo", pred=lambda s: s.counters.get("received.sim/event", 0) == 20, timeout=10)
    assert "rejected.sim/event" not in harness.status("echo").counters
    first = echoed.wait_for(timeout=10)
    assert first.detail in {str(i) for i in range(20)}


USER_TESTS = '''
import os
import signal

from shared.bus.messages import MotorState


def test_dies_during_expect(humanav_start, humanav_bus):
    humanav_start("motor-bridge", settings={"motor.driver": "null"})
    os.kill(humanav_bus.child("motor-bridge").pid, signal.SIGKILL)
    humanav_bus.expect(humanav_bus.keys.motor_state, MotorState, lambda m: False, timeout=30)


def test_dies_after_the_last_check(humanav_start, humanav_bus):
    humanav_start("motor-bridge", settings={"motor.driver": "null"})
    humanav_bus.expect(humanav_bus.keys.motor_state, MotorState)
    c = humanav_bus.child("motor-bridge")
    os.kill(c.pid, signal.SIGKILL)
    c.proc.wait(10)


def test_timeout_shows_the_logs(humanav_bus):
    humanav_bus.expect(humanav_bus.keys.motor_state, MotorState, timeout=0.2)
'''


@pytest.mark.integration
def test_plugin_in_a_project_of_its_own_fails_tests_with_the_processes_logs(tmp_path):
    """The entry point (pytest11: humanav) in a directory outside the repository, no conftest."""
    (tmp_path / "test_user.py").write_text(textwrap.dedent(USER_TESTS))
    env = {k: v for k, v in os.environ.items() if not k.startswith(("HUMANAV_", "PYTEST_"))}
    out = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "test_user.py"], cwd=tmp_path,
                         env=env, capture_output=True, text=True, timeout=240)  # fmt: skip
    text = out.stdout + out.stderr
    assert out.returncode == 1, text
    assert "2 failed, 1 passed, 1 error" in text, text
    assert "ServiceDied: motor-bridge exited with code -9 during the test" in text, text
    assert "ERROR at teardown of test_dies_after_the_last_check" in text, text
    assert "HarnessTimeout: no message within 0.2 s on key 'humanav/walker1/motor/state', model MotorState" in text, text
    assert "humanav processes (call: last lines; full logs in" in text and "router up (pid" in text, text
    assert "motor-bridge up (pid" in text, text
    logs = re.search(r"teardown: last lines; full logs in (\S+humanav-logs)\)", text)
    assert logs, text  # kept per test, under pytest's basetemp
    assert "motor-bridge up (pid" in (Path(logs.group(1)) / "motor-bridge.log").read_text()
