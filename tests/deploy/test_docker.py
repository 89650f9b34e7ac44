"""``docker compose up`` for real: the image built with nothing but PyPI and the Debian mirror
(deploy/base-image.sh, deploy/build-image.sh), the stack of compose.yaml + deploy/compose.local.yaml
(the router from the humanav image: same json5, ACL and users) + a test override (free host ports,
the users secret and .env in tmp_path, the simulated person), then, as an outside client through the
published ports: every container healthy; unauthenticated sessions refused; the initial pose, a
destination through the API, the mission and the steering on the bus; a non-controller's steering
never applied; the controller's process SIGKILLed and restarted by Docker while the motor bridge holds
zero torque; ``down -v`` leaves nothing behind.

Skips only when no Docker engine can run here, saying why (no docker / docker-compose client, no
dockerd, dockerd refuses to start; mmdebstrap missing while the base image is absent). ``bash .ci/run``
installs docker.io, docker-compose and mmdebstrap and starts dockerd. Timings (build, up → healthy,
restart → healthy) are printed as one JSON line ``deploy-timings {...}`` (``pytest -s``); nothing here
asserts a duration.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import pytest
import yaml

from services import compose
from services.launcher import free_port
from services.registry import SERVICES
from shared.bus.keys import Keys
from shared.bus.messages import ControllerDiagnostics, Heartbeat, Mission, MotorState, Pose, SteeringCommand, encode
from shared.bus.session import BusError, open_bus
from shared.settings import REPO_ROOT, BusSettings, MotorSettings
from tests.factories import wait_until

pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.timeout(1800)]

ROBOT = "walker1"
BASE_IMAGE = "humanav-base:bookworm"
CONTAINERS = [compose.ROUTER_SERVICE] + [s.name for s in SERVICES]  # optional ones too: the test asks for their profiles
PROFILES = sorted({s.profile for s in SERVICES if s.profile})  # the recorder's ``record``
START = (4.0, 10.0, 0.0)  # cross map, west arm (the demo's start); the person walks to GOAL
GOAL = (10.0, 16.0)
START_FILE = "/data/sim-start"  # the simulated person waits for it (at most 60 s), created once the mission is on
TIMINGS: dict[str, Any] = {}


def _tail(text: str, n: int = 40) -> str:
    return "\n".join(text.splitlines()[-n:])


def _run(cmd: list[str], *, timeout: float = 120, check: bool = True, env: dict[str, str] | None = None,
         cwd: Path = REPO_ROOT) -> subprocess.CompletedProcess[str]:  # fmt: skip
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env, cwd=cwd)
    if check and out.returncode != 0:
        raise AssertionError(f"{' '.join(cmd[:6])} … exited {out.returncode}:\n{_tail(out.stdout)}\n{_tail(out.stderr)}")
    return out


def _clean_env() -> dict[str, str]:
    """The caller's environment without HUMANAV_* (compose interpolation must come from the test's .env only)."""
    return {k: v for k, v in os.environ.items() if not k.startswith(("HUMANAV_", "COMPOSE_"))}


# ---------------------------------------------------------------------- the engine
@dataclass
class Engine:
    docker: str
    compose: str
    started: subprocess.Popen[bytes] | None = None

    def __call__(self, *args: str, timeout: float = 120, check: bool = True) -> subprocess.CompletedProcess[str]:
        return _run([self.docker, *args], timeout=timeout, check=check, env=_clean_env())


def _engine_answers(docker: str) -> bool:
    return subprocess.run([docker, "info"], capture_output=True, timeout=30).returncode == 0


@pytest.fixture(scope="module")
def engine(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Engine]:
    """A Docker engine: the running one, else dockerd started here (root only) and stopped afterwards."""
    docker, dc = shutil.which("docker"), shutil.which("docker-compose")
    if docker is None or dc is None:
        pytest.skip("docker / docker-compose clients not installed (Debian docker.io, docker-compose; .ci/run installs them)")
    eng = Engine(docker, dc)
    if not _engine_answers(docker):
        dockerd = shutil.which("dockerd")
        if dockerd is None or os.geteuid() != 0:
            pytest.skip("no Docker engine answers and dockerd cannot be started here "
                        f"({'dockerd not installed' if dockerd is None else 'not root'}; .ci/run starts it)")  # fmt: skip
        log = tmp_path_factory.mktemp("dockerd") / "dockerd.log"
        with log.open("wb") as fh:
            eng.started = subprocess.Popen([dockerd], stdout=fh, stderr=subprocess.STDOUT, start_new_session=True)
        up = wait_until(lambda: eng.started.poll() is not None or _engine_answers(docker), timeout=60, period=0.5)
        if not up or eng.started.poll() is not None:
            eng.started.terminate()
            pytest.skip(f"dockerd cannot run here: {_tail(log.read_text(errors='replace'), 5)}")
    try:
        yield eng
    finally:
        if eng.started is not None:
            eng.started.send_signal(signal.SIGTERM)
            with contextlib.suppress(subprocess.TimeoutExpired):
                eng.started.wait(60)


# ---------------------------------------------------------------------- the image
@dataclass
class Image:
    tag: str
    size_bytes: int


@pytest.fixture(scope="module")
def image(engine: Engine, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Image]:
    """The offline build exactly as documented (deploy/base-image.sh once, then deploy/build-image.sh), under a
    tag of its own (removed afterwards, with the base image when this test made it)."""
    made_base = False
    if engine("image", "inspect", BASE_IMAGE, check=False).returncode != 0:
        if shutil.which("mmdebstrap") is None:
            pytest.skip(f"mmdebstrap not installed and no {BASE_IMAGE} image (apt-get install mmdebstrap; .ci/run does)")
        t0 = time.monotonic()
        _run(["bash", "deploy/base-image.sh", BASE_IMAGE], timeout=900, env=_clean_env())
        TIMINGS["base_image_s"] = round(time.monotonic() - t0, 1)
        made_base = True
    tag = f"humanav-test:{secrets.token_hex(4)}"
    log = tmp_path_factory.mktemp("build") / "build.log"
    t0 = time.monotonic()
    out = _run(["bash", "deploy/build-image.sh", "-t", tag, "--base", BASE_IMAGE], timeout=1200, check=False,
               env={**_clean_env(), "PYTHON": sys.executable})  # fmt: skip
    log.write_text(out.stdout + out.stderr)
    TIMINGS["build_s"] = round(time.monotonic() - t0, 1)
    try:
        assert out.returncode == 0, f"deploy/build-image.sh failed ({log}):\n{_tail(out.stdout + out.stderr, 60)}"
        size = int(engine("image", "inspect", "-f", "{{.Size}}", tag).stdout)
        TIMINGS["image_mb"] = round(size / 1e6)
        yield Image(tag, size)
    finally:
        engine("rmi", "-f", tag, check=False)
        if made_base:
            engine("rmi", BASE_IMAGE, check=False)


# ---------------------------------------------------------------------- the stack
@dataclass
class Stack:
    engine: Engine
    image: Image
    project: str
    files: list[Path]
    env_file: Path
    passwords: dict[str, str]
    token: str
    api_port: int
    bus_port: int
    keys: Keys = field(default_factory=lambda: Keys(ROBOT))
    up_t0: float = 0.0
    ids: dict[str, str] = field(default_factory=dict)

    def compose(self, *args: str, timeout: float = 180, check: bool = True) -> subprocess.CompletedProcess[str]:
        files = [a for f in self.files for a in ("-f", str(f))]
        profiles = [a for p in PROFILES for a in ("--profile", p)]
        cmd = [self.engine.compose, "-p", self.project, "--env-file", str(self.env_file), *files, *profiles, *args]
        return _run(cmd, timeout=timeout, check=check, env=_clean_env())

    @property
    def api(self) -> str:
        return f"http://127.0.0.1:{self.api_port}"

    @property
    def endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.bus_port}"

    def session(self, user: str | None, password: str | None = None, wait_s: float = 0.0) -> Any:
        pw = password if password is not None else self.passwords.get(user or "")
        s = BusSettings(robot_id=ROBOT, connect=[self.endpoint], listen=[], user=user, password=pw)
        return open_bus(s, keys=self.keys, wait_s=wait_s)

    def container(self, service: str) -> str:
        """Container id (a restart keeps the container, so the id is looked up once)."""
        if not self.ids:
            out = self.engine("ps", "-a", "--filter", f"label=com.docker.compose.project={self.project}",
                              "--format", '{{.ID}} {{.Label "com.docker.compose.service"}}').stdout  # fmt: skip
            self.ids = {svc: cid for cid, svc in (ln.split() for ln in out.splitlines() if ln.strip())}
        assert service in self.ids, f"no container for {service}: {self.ids}"
        return self.ids[service]

    def inspect(self, *services: str) -> dict[str, dict[str, Any]]:
        """service → {"State": …, "RestartCount": …} in one docker call."""
        ids = [self.container(s) for s in services]
        out = self.engine("inspect", "-f", '{"State": {{json .State}}, "RestartCount": {{.RestartCount}}}', *ids).stdout
        return dict(zip(services, (json.loads(ln) for ln in out.splitlines() if ln.strip()), strict=True))

    def restarts(self, service: str) -> int:
        return int(self.inspect(service)[service]["RestartCount"])

    def health(self) -> dict[str, str]:
        return {n: _status(v["State"]) for n, v in self.inspect(*CONTAINERS).items()}

    def leftovers(self) -> dict[str, list[str]]:
        label = f"label=com.docker.compose.project={self.project}"
        return {kind: self.engine(*cmd, "--filter", label, "-q").stdout.split()
                for kind, cmd in (("containers", ["ps", "-a"]), ("volumes", ["volume", "ls"]),
                                  ("networks", ["network", "ls"]))}  # fmt: skip


def _status(state: dict[str, Any]) -> str:
    """Docker's health status (``starting`` / ``healthy`` / ``unhealthy``), else the container status."""
    return (state.get("Health") or {}).get("Status", state.get("Status", "?"))


def _test_override(users_file: Path) -> dict[str, Any]:
    """What the test changes on top of compose.yaml + deploy/compose.local.yaml: the users secret in tmp_path and a
    simulated person on the cross map (waiting for START_FILE). The localiser starts from nothing: the cross map has
    no markers, the initial pose comes through the API (``POST /robots/{id}/pose``)."""
    scenario = {"map": "cross", "start": list(START), "goal": list(GOAL), "profile": "diligent", "start_file": START_FILE}
    services: dict[str, Any] = {"motor-bridge": {"environment": {"HUMANAV_SIM__SCENARIO": json.dumps(scenario)}}}
    return {"services": services, "secrets": {compose.USERS_SECRET: {"file": str(users_file)}}}


@pytest.fixture(scope="module")
def stack(engine: Engine, image: Image, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    tmp = tmp_path_factory.mktemp("stack")
    env_file, users_file = tmp / ".env", tmp / "users.txt"
    compose.write_secrets(env_file, users_file)
    api_port, bus_port = free_port(), free_port()
    with env_file.open("a") as fh:
        fh.write(f"HUMANAV_IMAGE={image.tag}\nHUMANAV_API_PORT={api_port}\nHUMANAV_BUS_PORT={bus_port}\n")
    override = tmp / "compose.test.yaml"
    override.write_text(yaml.safe_dump(_test_override(users_file), sort_keys=False))
    dotenv = compose.read_env_file(env_file)
    passwords = {u: dotenv[compose.password_var(u)] for u in compose.acl_users()}
    s = Stack(engine, image, f"humanavtest{secrets.token_hex(4)}",
              [REPO_ROOT / "compose.yaml", REPO_ROOT / "deploy" / "compose.local.yaml", override],
              env_file, passwords, dotenv["HUMANAV_API_TOKEN"], api_port, bus_port)  # fmt: skip
    try:
        t0 = time.monotonic()
        s.compose("up", "-d", "--no-build", timeout=300)
        TIMINGS["up_d_s"] = round(time.monotonic() - t0, 1)
        s.up_t0 = t0
        yield s
    finally:
        s.compose("down", "-v", "--remove-orphans", "--timeout", "20", check=False, timeout=300)
        print("deploy-timings", json.dumps(TIMINGS, sort_keys=True))


# ---------------------------------------------------------------------- the tests (in order)
def test_image_is_runtime_only(engine: Engine, image: Image):
    """Non-root, entrypoint humanav, CPU torch, no build tools, no wheel or pip cache left in the runtime stage."""
    cfg = json.loads(engine("image", "inspect", "-f", "{{json .Config}}", image.tag).stdout)
    assert cfg["User"].split(":")[0] == "humanav" and cfg["Entrypoint"] == ["humanav"]
    probe = ("import torch, shutil, os; print(torch.__version__); print([t for t in ('gcc', 'cc', 'make', 'strip') "
             "if shutil.which(t)]); print(os.path.exists('/wheels'), os.path.exists('/root/.cache/pip'))")
    out = engine("run", "--rm", "--user", "0", "--entrypoint", "python", image.tag, "-c", probe).stdout.split("\n")
    assert out[0].endswith("+cpu"), out
    assert out[1] == "[]", f"build tools in the runtime image: {out[1]}"
    assert out[2] == "False False", "the torch wheel or a pip cache reached the runtime image"
    print(f"image {image.tag}: {image.size_bytes / 1e6:.0f} MB")


def test_every_service_becomes_healthy(stack: Stack):
    """A container that cannot import the code, or whose service never gets alive, never turns healthy (the wait
    ends early when a container exits and is restarted, or is declared unhealthy)."""
    last: dict[str, tuple[str, int]] = {}

    def settled() -> bool:
        last.update({n: (_status(v["State"]), v["RestartCount"]) for n, v in stack.inspect(*CONTAINERS).items()})
        return all(h == "healthy" for h, _ in last.values()) or any(h == "unhealthy" or r > 0 for h, r in last.values())

    wait_until(settled, timeout=300, period=0.5)
    TIMINGS["up_to_all_healthy_s"] = round(time.monotonic() - stack.up_t0, 1)
    bad = [n for n, (h, r) in last.items() if h == "unhealthy" or r > 0] or [n for n, (h, _) in last.items() if h != "healthy"]
    if bad:
        logs = stack.compose("logs", "--no-color", "--tail", "25", *bad, check=False).stdout
        raise AssertionError(f"not healthy (status, restarts): { {n: last[n] for n in bad} }\n{_tail(logs, 80)}")
    r = httpx.get(f"{stack.api}/health", timeout=10)
    assert r.status_code == 200 and r.json()["bus"] is True, r.text


def test_only_authenticated_sessions_and_ops_reads_every_service(stack: Stack):
    for user, pw in ((None, None), ("ops", "wrong"), ("controller", stack.passwords["ops"]), ("nobody", "x")):
        with pytest.raises(BusError), stack.session(user, pw):
            pass
    with stack.session("ops", wait_s=10) as ops:
        alive = set(ops.alive(timeout=2.0))
    assert {stack.keys.alive(n) for n in [*CONTAINERS[1:], "router"]} <= alive, sorted(alive)


@dataclass
class Recorder:
    """Everything ``ops`` sees (topics by key) plus the decoded messages the tests look at."""

    topics: set[str] = field(default_factory=set)
    motor: list[MotorState] = field(default_factory=list)
    steering: list[SteeringCommand] = field(default_factory=list)
    diag: list[ControllerDiagnostics] = field(default_factory=list)
    missions: list[Mission] = field(default_factory=list)
    poses: list[Pose] = field(default_factory=list)
    controller_hb: list[Heartbeat] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def attach(self, bus: Any) -> None:
        k = bus.keys

        def add(lst: list[Any]) -> Any:
            def cb(m: Any) -> None:
                with self.lock:
                    lst.append(m)

            return cb

        bus.session.declare_subscriber(f"humanav/{ROBOT}/**", lambda s: self._raw(str(s.key_expr)))
        bus.subscribe(k.motor_state, MotorState, add(self.motor))
        bus.subscribe(k.steering, SteeringCommand, add(self.steering))
        bus.subscribe(k.controller_diag, ControllerDiagnostics, add(self.diag))
        bus.subscribe(k.mission, Mission, add(self.missions))
        bus.subscribe(k.pose, Pose, add(self.poses))
        bus.subscribe(k.heartbeat("controller"), Heartbeat, add(self.controller_hb))

    def _raw(self, key: str) -> None:
        with self.lock:
            self.topics.add(key.split(f"humanav/{ROBOT}/", 1)[1])

    def snapshot(self, name: str) -> Any:
        with self.lock:
            return getattr(self, name).copy()


@pytest.fixture(scope="module")
def ops(stack: Stack) -> Iterator[Recorder]:
    rec = Recorder()
    with stack.session("ops", wait_s=30) as bus:
        rec.attach(bus)
        yield rec


def _post_pose(stack: Stack, ops: Recorder) -> None:
    """The initial pose through the API, as a user starting from nothing would; then it is on the bus."""
    body = {"x": START[0], "y": START[1], "theta": START[2]}
    assert httpx.post(f"{stack.api}/robots/{ROBOT}/pose", json=body, timeout=30).status_code == 401
    r = httpx.post(f"{stack.api}/robots/{ROBOT}/pose", json=body, timeout=30,
                   headers={"Authorization": f"Bearer {stack.token}"})  # fmt: skip
    assert r.status_code in (200, 202), r.text

    def at_start() -> bool:
        p = ops.snapshot("poses")
        return bool(p) and math.hypot(p[-1].x_m - START[0], p[-1].y_m - START[1]) < 0.5

    assert wait_until(at_start, timeout=60, period=0.1), f"no pose near {START} on the bus: {ops.snapshot('poses')[-1:]}"


def test_pose_destination_mission_and_steering(stack: Stack, ops: Recorder):
    _post_pose(stack, ops)
    body = {"x": GOAL[0], "y": GOAL[1]}
    assert httpx.post(f"{stack.api}/robots/{ROBOT}/destination", json=body, timeout=30).status_code == 401
    r = httpx.post(f"{stack.api}/robots/{ROBOT}/destination", json=body, timeout=60,
                   headers={"Authorization": f"Bearer {stack.token}"})  # fmt: skip
    assert r.status_code == 201, r.text
    mid = r.json()["mission_id"]
    assert wait_until(lambda: any(m.mission_id == mid for m in ops.snapshot("missions")), timeout=30), "mission not on the bus"
    assert wait_until(lambda: any(d.mission_id == mid for d in ops.snapshot("diag")), timeout=30), "controller never took it"
    stack.engine("exec", stack.container("motor-bridge"), "touch", START_FILE)  # the person starts walking

    def guiding() -> bool:
        return any(c.mission_id == mid and c.mode == "guiding" for c in ops.snapshot("steering")[-200:])

    ok = wait_until(guiding, timeout=60, period=0.1)
    modes = {(d.mode, getattr(d, "reason", None)) for d in ops.snapshot("diag")[-50:]}
    assert ok, f"no guiding steering for {mid}; controller modes {modes}"
    assert wait_until(lambda: any(m.state == "ok" for m in ops.snapshot("motor")[-20:]), timeout=10)
    expected = {"odometry", "wheels", "motor/state", "pose", "window", "confidence", "steering", "controller/diag",
                "mission", *(f"heartbeat/{s.name}" for s in SERVICES)}  # fmt: skip
    assert wait_until(lambda: expected <= ops.snapshot("topics"), timeout=20), sorted(expected - ops.snapshot("topics"))
    steer = [c for c in ops.snapshot("steering") if c.mission_id == mid]
    TIMINGS["max_guiding_torque_nm"] = round(max(max(abs(c.torque_left_nm), abs(c.torque_right_nm)) for c in steer), 3)


def _sigkill(stack: Stack, service: str) -> int:
    """SIGKILL the service's process (PID 1 of its container) from the host, as a crash would: Docker restarts
    it (``docker kill`` would count as a manual stop and would not be restarted)."""
    pid = int(stack.engine("inspect", "-f", "{{.State.Pid}}", stack.container(service)).stdout)
    assert pid > 0
    try:
        os.kill(pid, signal.SIGKILL)
    except PermissionError:  # not root: a helper container in the host's PID namespace
        stack.engine("run", "--rm", "--pid=host", "--user", "0", "--entrypoint", "python", stack.image.tag, "-c",
                     f"import os, signal; os.kill({pid}, signal.SIGKILL)")  # fmt: skip
    return pid


def test_sigkilled_controller_is_restarted_while_the_bridge_holds_zero_torque(stack: Stack, ops: Recorder):
    assert wait_until(lambda: any(m.state == "ok" for m in ops.snapshot("motor")[-20:]), timeout=30), (
        "the bridge is not applying controller commands before the kill")
    before = stack.restarts("controller")
    _sigkill(stack, "controller")
    t_kill = time.time()
    # the restarted process: its first heartbeat (stamped by the new process, after the kill)
    assert wait_until(lambda: any(h.stamp_s > t_kill for h in ops.snapshot("controller_hb")), timeout=120), (
        "the controller never came back on the bus")
    t_back = min(h.stamp_s for h in ops.snapshot("controller_hb") if h.stamp_s > t_kill)
    TIMINGS["restart_to_first_heartbeat_s"] = round(t_back - t_kill, 2)
    last: dict[str, Any] = {}

    def healthy_again() -> bool:
        last.update(stack.inspect("controller")["controller"])
        return _status(last["State"]) == "healthy" and last["RestartCount"] == before + 1

    assert wait_until(healthy_again, timeout=120, period=0.25), f"controller not healthy again: {last}"
    TIMINGS["restart_to_healthy_s"] = round(time.time() - t_kill, 1)
    # the bridge's contract: a command applies for motor.watchdog_s after its controller published it (the
    # dead one published nothing after t_kill), and never without a live controller with fresh heartbeats
    grace = MotorSettings.model_fields["watchdog_s"].default + 1.0 / MotorSettings.model_fields["rate_hz"].default + 0.05
    # the new controller is live from its first heartbeat; the bridge may have it before this observer does (a DROP
    # sample shed on the way here): its first command (the sequence starts again) marks it too. The dead one's
    # commands keep their old sequence numbers, so torque from them is still caught below.
    motor = ops.snapshot("motor")
    last_seq = max((m.last_command_seq for m in motor if m.stamp_s < t_kill), default=-1)
    t_live = min([t_back] + [m.stamp_s for m in motor if m.stamp_s > t_kill and 0 <= m.last_command_seq < last_seq])
    window = [m for m in motor if t_kill + grace < m.stamp_s < t_live]
    assert len(window) > 10, f"the motor bridge published {len(window)} states while the controller was down"
    applied = [m for m in window if m.applied_left_nm != 0.0 or m.applied_right_nm != 0.0 or m.state == "ok"]
    assert not applied, f"torque applied without a controller: {applied[:3]}"
    first_zero = next(m.stamp_s for m in ops.snapshot("motor") if m.stamp_s > t_kill and m.state != "ok")
    TIMINGS["kill_to_zero_torque_ms"] = round((first_zero - t_kill) * 1000, 1)
    assert stack.restarts("motor-bridge") == 0 and stack.health()["motor-bridge"] == "healthy"


def test_non_controller_steering_never_reaches_the_motor_bridge(stack: Stack, ops: Recorder):
    """``ops`` and the classifier's user put steering with sequence numbers no controller uses; the same
    subscriber sees the controller's steering (the route exists) and never theirs; the bridge never applies them."""
    first = 10**9
    n0 = len(ops.snapshot("motor"))
    with stack.session("ops") as o, stack.session("classifier") as c:
        for i in range(20):
            cmd = SteeringCommand(robot_id=ROBOT, seq=first + i, torque_left_nm=3.0, torque_right_nm=-3.0, mode="guiding")
            (o if i % 2 else c).session.put(stack.keys.steering, encode(cmd))
            time.sleep(0.02)
        # bounded by messages, not time: 200 more motor states and controller commands sent after the intruders'
        k = len(ops.snapshot("steering"))
        assert wait_until(lambda: len(ops.snapshot("steering")) > k + 20 and len(ops.snapshot("motor")) > n0 + 200,
                          timeout=30), "controller or motor bridge stopped publishing"  # fmt: skip
    seen = [c.seq for c in ops.snapshot("steering") if c.seq >= first]
    applied = [m.last_command_seq for m in ops.snapshot("motor")[n0:] if m.last_command_seq >= first]
    assert not seen, f"intruders' steering was routed: seq {seen[:5]}"
    assert not applied, f"the motor bridge took an intruder's command: seq {applied[:5]}"


def test_down_removes_everything(stack: Stack):
    t0 = time.monotonic()
    stack.compose("down", "-v", "--remove-orphans", "--timeout", "20", timeout=300)
    TIMINGS["down_s"] = round(time.monotonic() - t0, 1)
    assert stack.leftovers() == {"containers": [], "volumes": [], "networks": []}
    for port in (stack.api_port, stack.bus_port):
        with pytest.raises(OSError):
            socket.create_connection(("127.0.0.1", port), timeout=2).close()
