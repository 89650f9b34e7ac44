"""Start the router and services as separate OS processes, wait for them, stop them.

Used by ``humanav up``, ``humanav demo``, the benchmarks and the test harness. Each child
is ``python -m services.cli run <name>`` (or ``router``) with its own environment; its
stdout/stderr are read by a thread that keeps a tail (for error messages) and optionally
streams lines with a ``[name]`` prefix.
"""

from __future__ import annotations

import collections
import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from shared.settings import REPO_ROOT


class LaunchError(RuntimeError):
    """A process did not start or did not become alive in time."""


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Child:
    name: str
    argv: list[str]
    proc: subprocess.Popen[bytes]
    tail: collections.deque[str] = field(default_factory=lambda: collections.deque(maxlen=60))
    reader: threading.Thread | None = None
    terminating: bool = False  # SIGTERM sent: a second one could end its graceful shutdown with −15

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc.poll() is None

    def log_tail(self, n: int = 30) -> str:
        return "\n".join(list(self.tail)[-n:])


class Stack:
    """A router plus services on one loopback port (or an existing router)."""

    def __init__(
        self,
        *,
        port: int | None = None,
        robot_id: str = "walker1",
        env: Mapping[str, str] | None = None,
        stream: IO[str] | None = None,
        log_dir: Path | None = None,
        router_config: str | Path = REPO_ROOT / "deploy" / "zenoh" / "router.json5",
        topology: str | None = None,
        peer_services: Iterable[str] | None = None,
    ) -> None:
        from shared.settings import get_settings

        bus = get_settings().bus
        #: ``bus.topology``: ``peer`` starts the services in ``peer_services`` in zenoh peer mode, each listening on
        #: its own free loopback port (:attr:`peer_endpoints`), linked directly to each other
        self.topology = topology or bus.topology
        self.peer_services = tuple(peer_services if peer_services is not None else bus.peer_services)
        self.peer_endpoints: dict[str, str] = {}
        self.port = port or free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.robot_id = robot_id
        self.base_env = dict(env or {})
        self.stream = stream
        self.log_dir = log_dir
        self.router_config = str(router_config)
        self.children: dict[str, Child] = {}
        self.signalled: set[str] = set()  # children sent a signal through :meth:`signal` (their exit is expected)
        self.closed = False  # :meth:`close`: nothing more is started (another thread may still be starting a run)
        self._lock = threading.Lock()

    # ------------------------------------------------------------------ env
    def env_for(self, extra: Mapping[str, str] | None = None) -> dict[str, str]:
        env = dict(os.environ)
        env.update(
            {
                "HUMANAV_BUS__CONNECT": json.dumps([self.endpoint]),
                "HUMANAV_BUS__LISTEN": "[]",
                "HUMANAV_BUS__MODE": "client",
                "HUMANAV_BUS__ROBOT_ID": self.robot_id,
                "PYTHONUNBUFFERED": "1",
            }
        )
        env.pop("HUMANAV_BUS__CONFIG_FILE", None)
        env.update(self.base_env)
        if extra:
            env.update(extra)
        return env

    # ------------------------------------------------------------------ processes
    def _spawn(self, name: str, argv: list[str], env: dict[str, str]) -> Child:
        with self._lock:  # started, its log read and registered before close() looks, or not started at all
            if self.closed:
                raise LaunchError(f"not starting {name}: the stack is shutting down")
            log_file = None
            if self.log_dir is not None:
                self.log_dir.mkdir(parents=True, exist_ok=True)
                log_file = open(self.log_dir / f"{name}.log", "a", encoding="utf-8")  # noqa: SIM115
            proc = subprocess.Popen(
                argv,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                env=env,
                cwd=str(REPO_ROOT),
                start_new_session=True,  # Ctrl-C goes to us; we stop children in order
            )
            child = Child(name=name, argv=argv, proc=proc)
            # its reader running before another thread (close() on SIGTERM) can find the child to stop and join
            child.reader = threading.Thread(target=self._read_log, args=(child, log_file), name=f"log-{name}",
                                            daemon=True)  # fmt: skip
            child.reader.start()
            self.children[name] = child
        return child

    def _read_log(self, child: Child, log_file: Any) -> None:
        """A child's output, line by line, into its tail, its log file and (if set) the stream."""
        assert child.proc.stdout is not None
        for raw in child.proc.stdout:
            line = raw.decode("utf-8", "replace").rstrip("\n")
            child.tail.append(line)
            if log_file is not None:
                log_file.write(line + "\n")
                log_file.flush()
            if self.stream is not None:
                with contextlib.suppress(Exception):
                    self.stream.write(f"[{child.name}] {line}\n")
                    self.stream.flush()
        if log_file is not None:
            log_file.close()

    def start_router(self, extra_env: Mapping[str, str] | None = None, args: Iterable[str] = ()) -> Child:
        argv = [sys.executable, "-m", "services.cli", "router", "--listen", self.endpoint, *args]
        if Path(self.router_config).is_file():  # an installed package has no deploy/: the router's built-in settings
            argv[4:4] = ["--config", self.router_config]
        return self._spawn("router", argv, self.env_for(extra_env))

    def topology_env(self, name: str) -> dict[str, str]:
        """The bus mode of ``name``: a client of the router, or (peer topology, a control-chain service) a peer on
        its own loopback port, the same port again when it restarts."""
        if self.topology != "peer" or name not in self.peer_services:
            return {}
        ep = self.peer_endpoints.setdefault(name, f"tcp/127.0.0.1:{free_port()}")
        return {"HUMANAV_BUS__MODE": "peer", "HUMANAV_BUS__LISTEN": json.dumps([ep])}

    def start_service(
        self, name: str, *, target: str | None = None, extra_env: Mapping[str, str] | None = None, args: Iterable[str] = ()
    ) -> Child:
        argv = [sys.executable, "-m", "services.cli", "run", name]
        if target:
            argv += ["--target", target]
        argv += list(args)
        return self._spawn(name, argv, self.env_for({**self.topology_env(name), **(extra_env or {})}))

    def wait_alive(self, names: Iterable[str], timeout: float = 30.0, *, user: str | None = None,
                   password: str | None = None) -> None:
        """Wait until each name's liveliness token is present; clear error otherwise.

        The watching session logs in as ``user`` / ``password`` (default: the stack's own
        ``HUMANAV_BUS__USER`` / ``HUMANAV_BUS__PASSWORD``, none on an open router); behind an
        ACL router that user must be allowed to read liveliness (``ops`` is)."""
        from shared.bus.keys import Keys
        from shared.bus.session import open_bus
        from shared.settings import BusSettings

        wanted = set(names)
        keys = Keys(self.robot_id)
        deadline = time.monotonic() + timeout
        if user is None:
            user, password = self.base_env.get("HUMANAV_BUS__USER"), self.base_env.get("HUMANAV_BUS__PASSWORD")
        bus_settings = BusSettings(robot_id=self.robot_id, connect=[self.endpoint], user=user or None,
                                   password=password or None)  # fmt: skip
        with open_bus(bus_settings, wait_s=max(0.5, timeout)) as bus:
            present: set[str] = set()
            while True:
                present = {keys.service_from_alive(k) for k in bus.alive(timeout=0.5)}
                if wanted <= present:
                    return
                for n in sorted(wanted - present):
                    c = self.children.get(n)
                    if c is not None and not c.alive():
                        raise LaunchError(
                            f"service {n!r} exited with code {c.proc.returncode} before becoming alive;"
                            f" last log lines:\n{c.log_tail()}"
                        )
                if time.monotonic() > deadline:
                    missing = sorted(wanted - present)
                    tails = "\n".join(
                        f"--- {n} ---\n{self.children[n].log_tail()}" for n in missing if n in self.children
                    )
                    raise LaunchError(f"not alive after {timeout:.0f} s: {', '.join(missing)}\n{tails}")
                time.sleep(0.1)

    def signal(self, name: str, sig: int) -> None:
        c = self.children[name]
        self.signalled.add(name)
        with contextlib.suppress(ProcessLookupError):
            os.kill(c.pid, sig)

    def stop(self, name: str, timeout: float = 5.0) -> int | None:
        c = self.children.get(name)
        if c is None:
            return None
        if c.alive():
            self._terminate(c)
            try:
                c.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                c.proc.kill()
                c.proc.wait(5)
        if c.reader is not None:
            c.reader.join(1.0)
        with self._lock:
            self.children.pop(name, None)
        return c.proc.returncode

    @staticmethod
    def _terminate(c: Child) -> None:
        """SIGCONT (a stopped child could not act on it) and SIGTERM, once: the service's handler shuts it down
        gracefully, and a second SIGTERM arriving after the handler is gone would kill it mid-shutdown (−15)."""
        if c.terminating:
            return
        c.terminating = True
        with contextlib.suppress(ProcessLookupError):
            c.proc.send_signal(signal.SIGCONT)
            c.proc.terminate()

    def stop_all(self, timeout: float = 5.0) -> dict[str, int | None]:
        """Every child stopped, the router last. Another thread (a demo's run) may be stopping or starting children
        meanwhile: the children are taken once, under the lock, and one it stopped first is simply gone."""
        codes: dict[str, int | None] = {}
        with self._lock:
            children = dict(self.children)
        names = [n for n in children if n != "router"]
        for n in reversed(names):
            self._terminate(children[n])
        for n in reversed(names):
            codes[n] = self.stop(n, timeout)
        if "router" in children:
            codes["router"] = self.stop("router", timeout)
        return codes

    def close(self, timeout: float = 5.0) -> dict[str, int | None]:
        """:meth:`stop_all` for good: a thread still starting services (a demo's run) gets a LaunchError instead of
        a process nobody would stop."""
        with self._lock:
            self.closed = True
        return self.stop_all(timeout)

    def __enter__(self) -> Stack:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def next_steps(settings: Any, names: list[str]) -> str | None:
    """What a user must do before the walker can be guided, said by ``humanav up`` once everything is alive:
    on a map without floor markers and no ``localiser.initial_pose`` the localiser waits for a pose."""
    if "localiser" not in names or settings.localiser.initial_pose is not None:
        return None
    try:
        from shared.maps.loading import load_map

        fmap = load_map(settings.maps.active)
    except Exception:  # noqa: BLE001 - the localiser says what is wrong with the map itself
        return None
    if fmap.markers:
        return None
    robot = settings.bus.robot_id
    ex = fmap.places[0] if fmap.places else None
    x, y = (round(ex.x, 2), round(ex.y, 2)) if ex is not None else (0.0, 0.0)
    where = f" (e.g. the place {ex.name!r} at {x:g}, {y:g})" if ex is not None else ""
    lines = [f"humanav up: map {fmap.name!r} has no floor markers and localiser.initial_pose is not set, so the "
             f"localiser waits to be told where the walker is{where}. Next:"]  # fmt: skip
    if "api" in names:
        url = f"http://{settings.api.host}:{settings.api.port}"
        lines += [f"  - open {url}/ , press 'Set pose', click where the walker stands and drag towards its heading; or",
                  f"  - curl -X POST {url}/robots/{robot}/pose -H \"Authorization: Bearer $HUMANAV_API__TOKEN\" "
                  f"-H 'Content-Type: application/json' -d '{{\"x\": {x:g}, \"y\": {y:g}, \"theta\": 0}}'",
                  f"  then send a destination (click the map, or POST {url}/robots/{robot}/destination)."]  # fmt: skip
    lines.append(f"  (any bus client may also put an InitialPose on humanav/{robot}/pose/initial; "
                 f"or start with HUMANAV_LOCALISER__INITIAL_POSE='[x, y, theta]')")  # fmt: skip
    return "\n".join(lines)


def run_up(names: list[str], *, port: int = 7447, timeout: float = 60.0, duration: float | None = None,
           stream: IO[str] | None = None, hint: Any = None) -> int:  # fmt: skip
    """``humanav up``: the router and ``names`` on 127.0.0.1:``port``, their logs streamed to ``stream``
    (default stdout), until SIGINT/SIGTERM, ``duration`` seconds or a child's exit (then 1, with its log tail).
    ``hint()``: what to do next, said once everything is alive (None: nothing)."""
    stream = stream or sys.stdout
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    stack = Stack(port=port, stream=stream)
    try:
        stack.start_router()
        stack.wait_alive(["router"], timeout=timeout)
        from services import registry

        first = [n for n in names if n in registry.BY_NAME and registry.get(n).profile]  # the recorder: see it all
        for group in (first, [n for n in names if n not in first]):
            for n in group:
                stack.start_service(n)
            stack.wait_alive(group, timeout=timeout)
        print(f"humanav up: router {stack.endpoint}; alive: {', '.join(names) or '(no services yet)'}", flush=True)
        text = hint() if hint is not None else None
        if text:
            print(text, flush=True)
        deadline = time.monotonic() + duration if duration else None
        while not stop.is_set():
            dead = [c.name for c in list(stack.children.values()) if not c.alive()]
            if dead:
                c = stack.children[dead[0]]
                print(f"humanav up: {dead[0]} exited ({c.proc.returncode}); stopping\n{c.log_tail()}", file=sys.stderr)
                return 1
            if deadline and time.monotonic() > deadline:
                break
            stop.wait(0.2)
        return 0
    except LaunchError as exc:
        print(f"humanav up: {exc}", file=sys.stderr)
        return 1
    finally:
        codes = stack.stop_all()
        print(f"humanav up: stopped ({', '.join(f'{k}={v}' for k, v in codes.items())})", flush=True)
