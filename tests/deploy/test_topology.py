"""The compose topology as plain processes: the router from the same json5 file compose
mounts (passwords generated in tmp_path), every service container started with its compose
command and environment, its compose healthcheck run for real. A container that cannot start
(e.g. ``No module named shared…``) fails the test."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import textwrap
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import pytest
import yaml

from services import registry
from services.compose import PUBLISHES
from services.launcher import free_port
from shared.bus.keys import Keys
from shared.bus.messages import MotorState, ServiceStatus
from shared.bus.session import topic_of
from shared.settings import REPO_ROOT
from tests.factories import wait_until

from .conftest import SecureRouter, router_config_copy, start_secure_router

pytestmark = [pytest.mark.integration, pytest.mark.slow]

COMPOSE = yaml.safe_load((REPO_ROOT / "compose.yaml").read_text())
HARDWARE = yaml.safe_load((REPO_ROOT / "deploy" / "compose.hardware.yaml").read_text())
_VAR = re.compile(r"\$\{([A-Za-z0-9_]+)(?::([-?])([^}]*))?\}")


def interpolate(value: str, env: Mapping[str, str]) -> str:
    """Compose variable interpolation (${VAR}, ${VAR:-default}, ${VAR:?error})."""

    def sub(m: re.Match[str]) -> str:
        name, op, arg = m.group(1), m.group(2), m.group(3)
        if env.get(name):
            return env[name]
        if op == "-":
            return arg
        raise AssertionError(f"compose needs {name}: {arg}")

    return _VAR.sub(sub, value)


def container_env(service: dict[str, Any], dotenv: Mapping[str, str], endpoint: str, tmp: Path) -> dict[str, str]:
    env = {k: interpolate(str(v), dotenv) for k, v in service["environment"].items()}
    assert env["HUMANAV_BUS__CONNECT"] == json.dumps(["tcp/zenoh:7447"])
    env["HUMANAV_BUS__CONNECT"] = json.dumps([endpoint])  # the compose network → loopback test port
    env["HUMANAV_API__DATA_DIR"] = str(tmp / "data")
    if "HUMANAV_API__HOST" in env:  # 0.0.0.0 inside a container; loopback here
        env["HUMANAV_API__HOST"] = "127.0.0.1"
        env["HUMANAV_API__PORT"] = str(free_port())
    return env


def run_healthcheck(
    service: dict[str, Any], env: Mapping[str, str], dotenv: Mapping[str, str]
) -> subprocess.CompletedProcess[str]:
    test = service["healthcheck"]["test"]
    assert test[0] == "CMD" and test[1] == "humanav"
    import os

    return subprocess.run([sys.executable, "-m", "services.cli", *test[2:]], env={**os.environ, **env},
                          capture_output=True, text=True, timeout=60, cwd=REPO_ROOT)  # fmt: skip


def router_file() -> Path:
    cmd = COMPOSE["services"]["zenoh"]["command"]
    return REPO_ROOT / "deploy" / "zenoh" / Path(cmd[cmd.index("-c") + 1]).name


class Topology:
    def __init__(self, router: SecureRouter, tmp: Path) -> None:
        from services.compose import read_env_file

        self.router = router
        self.tmp = tmp
        self.dotenv = read_env_file(router.env_file)

    def env(self, name: str) -> dict[str, str]:
        return container_env(COMPOSE["services"][name], self.dotenv, self.router.endpoint, self.tmp)

    def start(self, name: str, timeout: float = 90.0) -> None:
        """Start one container's command with its compose environment; wait for its token."""
        cmd = COMPOSE["services"][name]["command"]
        assert cmd[:2] == ["run", name]
        self.router.stack.start_service(name, extra_env=self.env(name), args=cmd[2:])
        self.router.wait_alive([name], timeout=timeout)


@pytest.fixture(scope="module")
def topology(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Topology]:
    """The router exactly as compose runs it (same json5 file, ACL and auth on)."""
    tmp = tmp_path_factory.mktemp("topology")
    assert router_file().name == "router-secure.json5"
    router = start_secure_router(tmp, router_file().name)
    try:
        with router.session("ops", wait_s=20.0):
            pass
        yield Topology(router, tmp)
    finally:
        router.stack.stop_all()


def test_motor_bridge_defaults_to_the_sim_driver(topology: Topology):
    assert topology.env("motor-bridge")["HUMANAV_MOTOR__DRIVER"] == "sim"


@pytest.mark.parametrize("name", [s.name for s in registry.SERVICES])
def test_compose_service_starts_and_passes_its_healthcheck(topology: Topology, name: str):
    """Services stay up after their test, so later ones run inside a growing topology."""
    if name == "classifier":
        from shared.settings import get_settings

        model = get_settings().classifier.model
        assert (REPO_ROOT / "models" / model).is_dir() or Path(model).is_dir(), (
            f"no trained model models/{model} (the image copies models/)")
    topology.start(name)
    child = topology.router.stack.children[name]
    assert child.alive(), child.log_tail()
    out = run_healthcheck(COMPOSE["services"][name], topology.env(name), topology.dotenv)
    assert out.returncode == 0, out.stdout + out.stderr
    assert f"{name}: healthy" in out.stdout
    # everything the service really publishes is allowed by the ACL (a denied put is silent)
    with topology.router.session("ops") as ops:
        got: list[ServiceStatus] = []
        ops.subscribe(ops.keys.status(name), ServiceStatus, got.append)
        wait_until(lambda: got, timeout=10)
    assert got, f"no status from {name}"
    keys = Keys("ROBOT")
    allowed = {topic_of(getattr(keys, a)) for a in PUBLISHES.get(name, ())} | {f"heartbeat/{name}", f"status/{name}"}
    sent = {c.removeprefix("sent.") for c in got[-1].counters if c.startswith("sent.")}
    assert sent <= allowed, f"{name} publishes {sorted(sent - allowed)}, which the ACL denies (services/compose.py PUBLISHES)"


def test_local_router_healthcheck(topology: Topology):
    """deploy/compose.local.yaml's router healthcheck, run with its environment against the router started like
    that container (``humanav router`` on the secure json5): healthy; unhealthy with a wrong password."""
    local = yaml.safe_load((REPO_ROOT / "deploy" / "compose.local.yaml").read_text())["services"]["zenoh"]
    env = {k: interpolate(str(v), topology.dotenv) for k, v in local["environment"].items()}
    assert env["HUMANAV_BUS__CONNECT"] == json.dumps(["tcp/127.0.0.1:7447"])
    env["HUMANAV_BUS__CONNECT"] = json.dumps([topology.router.endpoint])  # the container's loopback → the test port
    topology.router.wait_alive(["router"])  # declared just after the router accepts sessions
    out = run_healthcheck(local, env, topology.dotenv)
    assert out.returncode == 0 and "router: healthy" in out.stdout, out.stdout + out.stderr
    bad = run_healthcheck(local, {**env, "HUMANAV_BUS__PASSWORD": "wrong"}, topology.dotenv)
    assert bad.returncode == 1, bad.stdout + bad.stderr


def test_healthcheck_fails_for_a_service_that_is_not_running(topology: Topology):
    env = topology.env("motor-bridge")
    out = run_healthcheck({"healthcheck": {"test": ["CMD", "humanav", "health", "nonexistent"]}}, env, topology.dotenv)
    assert out.returncode == 1
    assert "unhealthy" in out.stdout


def test_healthcheck_fails_without_a_router(tmp_path: Path):
    env = container_env(COMPOSE["services"]["motor-bridge"], {"HUMANAV_PASSWORD_MOTOR_BRIDGE": "x"},
                        f"tcp/127.0.0.1:{free_port()}", tmp_path)  # fmt: skip
    out = run_healthcheck(COMPOSE["services"]["motor-bridge"], {**env, "HUMANAV_BUS__CONNECT": env["HUMANAV_BUS__CONNECT"]}, {})
    assert out.returncode == 1


PLUGIN = '''
"""A stand-in for the real walker driver, plugged in exactly as deploy/README.md describes."""
from services.motor_bridge import MotorBridge  # noqa: F401  (the --target class)
from services.motor_bridge.drivers import NullDriver, register_driver


class FakeWalkerDriver(NullDriver):
    name = "fake-walker"

    def __init__(self, settings):
        super().__init__(settings)
        self.device = settings.motor.hardware_device


register_driver("hardware", FakeWalkerDriver)
'''


def test_hardware_override_plugs_a_registered_driver(tmp_path: Path):
    plugins = tmp_path / "plugins"
    plugins.mkdir()
    (plugins / "walker_driver.py").write_text(textwrap.dedent(PLUGIN))
    router = start_secure_router(tmp_path)
    try:
        from services.compose import read_env_file

        dotenv = read_env_file(router.env_file)
        base = COMPOSE["services"]["motor-bridge"]
        hw = HARDWARE["services"]["motor-bridge"]
        env = container_env(base, dotenv, router.endpoint, tmp_path)
        env.update({k: interpolate(str(v), dotenv) for k, v in hw["environment"].items()})
        assert env["HUMANAV_MOTOR__DRIVER"] == "hardware"
        assert hw["volumes"][0].rsplit(":", 2)[1] == env["PYTHONPATH"] == "/app/plugins"
        env["PYTHONPATH"] = str(plugins)  # the bind mount's source
        cmd = [interpolate(c, dotenv) for c in hw["command"]]
        assert cmd[:2] == ["run", "motor-bridge"] and cmd[2:] == ["--target", "walker_driver:MotorBridge"]
        router.stack.start_service("motor-bridge", extra_env=env, args=cmd[2:])
        with router.session("ops", wait_s=20.0) as ops:
            router.wait_alive(["motor-bridge"])
            got: list[MotorState] = []
            ops.subscribe(ops.keys.motor_state, MotorState, got.append)
            wait_until(lambda: got, timeout=10)
        assert got and got[-1].driver == "fake-walker"
        out = run_healthcheck(base, env, dotenv)
        assert out.returncode == 0, out.stdout + out.stderr
    finally:
        router.stack.stop_all()


def test_router_config_copy_keeps_the_rules(tmp_path: Path):
    import json5

    src = router_file()
    dst = router_config_copy(src, tmp_path / "r.json5", **{"transport/auth/usrpwd/dictionary_file": "/x"})
    a, b = json5.loads(src.read_text()), json5.loads(dst.read_text())
    assert a["access_control"] == b["access_control"] and b["transport"]["auth"]["usrpwd"]["dictionary_file"] == "/x"
