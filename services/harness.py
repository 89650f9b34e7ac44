"""Pub/sub test harness: a router on a free loopback port, real service processes, typed I/O.

    with Harness() as h:
        h.start("motor-bridge", env={"HUMANAV_MOTOR__DRIVER": "null"})
        h.publish(h.keys.steering, SteeringCommand(...))
        state = h.expect(h.keys.motor_state, MotorState, lambda m: m.state == "ok", timeout=2)

The pytest plugin (services/pytest_plugin.py, entry point ``pytest11: humanav``) yields one per test as
``humanav_harness`` (``harness`` in this repository's tests); docs/testing-against-the-bus.md. Everything binds
127.0.0.1 only: the router listens on ``tcp/127.0.0.1:<free port>``, services are clients.
"""

from __future__ import annotations

import json
import os
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, Generic, TypeVar

from services.launcher import Child, Stack
from shared.bus.keys import Keys
from shared.bus.messages import DecodeError, Message, decode, encode
from shared.bus.session import Bus, TypedPublisher, open_bus, topic_of
from shared.settings import BusSettings

M = TypeVar("M", bound=Message)


class HarnessTimeout(AssertionError):
    """An awaited message did not arrive in time (the message says which key, model, what did arrive)."""


class ServiceDied(AssertionError):
    """A service started by the harness exited during the test (the message holds its last log lines)."""


def _short(obj: Any, limit: int = 400) -> str:
    text = repr(obj)
    return text if len(text) <= limit else text[:limit] + f"… ({len(text)} chars)"


class Collector(Generic[M]):
    """Collects every decoded message on a key (thread-safe); counts the payloads that did not decode.

    ``wait_for`` fails with :class:`HarnessTimeout` naming the key, the model, how many messages arrived
    (and how many did not decode) and the last one; with a ``check`` (the harness's: a started service
    that died) it fails as soon as that raises."""

    def __init__(self, key: str = "?", model: type[M] | None = None, check: Callable[[], None] | None = None) -> None:
        self.key = key
        self.model = model
        self.items: list[tuple[float, M]] = []
        self.undecodable = 0
        self.last_error: str | None = None  # why the last undecodable payload was refused
        self._check = check
        self._lock = threading.Lock()
        self._cv = threading.Condition(self._lock)

    def add(self, m: M) -> None:
        with self._cv:
            self.items.append((time.time(), m))
            self._cv.notify_all()

    def add_undecodable(self, reason: str) -> None:
        with self._cv:
            self.undecodable += 1
            self.last_error = reason
            self._cv.notify_all()

    @property
    def messages(self) -> list[M]:
        with self._lock:
            return [m for _, m in self.items]

    @property
    def last(self) -> M | None:
        with self._lock:
            return self.items[-1][1] if self.items else None

    def __len__(self) -> int:
        with self._lock:
            return len(self.items)

    def clear(self) -> None:
        with self._lock:
            self.items.clear()

    def describe(self) -> str:
        """What arrived on the key so far (for error messages)."""
        name = self.model.__name__ if self.model is not None else "?"
        with self._lock:
            n, bad, last, err = len(self.items), self.undecodable, self.items[-1][1] if self.items else None, self.last_error
        text = f"key {self.key!r}, model {name}: {n} message(s) arrived"
        if bad:
            text += f", {bad} more did not decode as {name} (last: {err})"
        text += f"; last: {_short(last)}" if n else ""
        return text

    def wait_for(self, pred: Callable[[M], bool] | None = None, timeout: float = 5.0, *, since: int = 0) -> M:
        deadline = time.monotonic() + timeout
        i = since
        while True:
            if self._check is not None:
                self._check()
            with self._cv:
                while i < len(self.items):
                    m = self.items[i][1]
                    i += 1
                    if pred is None or pred(m):
                        return m
                left = deadline - time.monotonic()
                if left > 0:
                    self._cv.wait(min(left, 0.25))
                    continue
            what = "no message" if pred is None else "no message matching the predicate"
            raise HarnessTimeout(f"{what} within {timeout:g} s on {self.describe()}")


def settings_env(overrides: Mapping[str, Any] | None) -> dict[str, str]:
    """Settings overrides as the processes' environment: ``{"motor.watchdog_s": 0.2}`` or
    ``{"motor": {"watchdog_s": 0.2}}`` → ``HUMANAV_MOTOR__WATCHDOG_S=0.2`` (non-strings as JSON)."""
    out: dict[str, str] = {}
    for key, value in (overrides or {}).items():
        if isinstance(value, Mapping):
            out.update(settings_env({f"{key}.{k}": v for k, v in value.items()}))
            continue
        section, _, name = key.partition(".")
        if not name:
            raise ValueError(f"setting {key!r}: give 'section.field' (e.g. 'motor.watchdog_s')")
        env = "HUMANAV_" + "__".join(p.upper() for p in key.split("."))
        out[env] = value if isinstance(value, str) else json.dumps(value)
    return out


def import_spec(obj: Any) -> tuple[str, str | None]:
    """A class or function → (``"module:qualname"``, the directory to put on the child's PYTHONPATH so that
    it imports; None when it imports already). A test module collected by pytest imports by its own name."""
    mod_name, qual = obj.__module__, obj.__qualname__
    if mod_name == "__main__" or "<locals>" in qual:
        raise ValueError(f"{qual} must be defined at the top level of an importable module (not {mod_name!r} or a"
                         " function body): the service process imports it by name")
    mod = sys.modules.get(mod_name)
    root = None
    if mod is not None and getattr(mod, "__file__", None):
        path = Path(mod.__file__).resolve()  # type: ignore[arg-type]
        depth = mod_name.count(".") + (1 if path.name == "__init__.py" else 0)
        root = str(path.parents[depth])
    return f"{mod_name}:{qual}", root


class Harness:
    """A router on a free loopback port, the services started by the test (real processes) and a typed
    client session. ``log_dir``: every process's output as ``<name>.log``."""

    def __init__(
        self,
        *,
        robot_id: str = "walker1",
        env: Mapping[str, str] | None = None,
        log_dir: Path | None = None,
        stream: Any = None,
        topology: str | None = None,
    ) -> None:
        self.stack = Stack(robot_id=robot_id, env=env, log_dir=log_dir, stream=stream, topology=topology)
        self.keys = Keys(robot_id)
        self.log_dir = log_dir
        self._bus_cm: Any = None
        self.bus: Bus | None = None
        self._pubs: dict[tuple[str, type], TypedPublisher[Any]] = {}
        self.started: list[str] = []  # every service started, in order (restarts included once)
        self.allowed_exits: set[str] = set()  # services the test stops or kills itself

    @property
    def endpoint(self) -> str:
        return self.stack.endpoint

    def bus_settings(self) -> BusSettings:
        return BusSettings(robot_id=self.keys.robot_id, connect=[self.endpoint], listen=[])

    # ------------------------------------------------------------------ lifecycle
    def open(self) -> Harness:
        self.stack.start_router()
        self._bus_cm = open_bus(self.bus_settings(), keys=self.keys, wait_s=20.0)
        self.bus = self._bus_cm.__enter__()
        return self

    def close(self) -> None:
        try:
            if self._bus_cm is not None:
                self._bus_cm.__exit__(None, None, None)
        finally:
            self._bus_cm = None
            self.bus = None
            self.stack.stop_all()

    def __enter__(self) -> Harness:
        return self.open()

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # ------------------------------------------------------------------ processes
    def start(
        self,
        *services: str | type,
        env: Mapping[str, str] | None = None,
        settings: Mapping[str, Any] | None = None,
        target: str | None = None,
        driver: str | Callable[..., Any] | None = None,
        wait: bool = True,
        timeout: float = 60.0,
    ) -> list[Child]:
        """Start services as processes and (``wait``) until each one's liveliness token is up.

        ``services``: registered names (services.registry) or your own :class:`services.base.Service`
        subclasses (named by their ``name``); ``settings``: overrides (:func:`settings_env`); ``env``: raw
        variables; ``driver``: the motor bridge's driver, a registered name or your own Driver class /
        ``factory(settings)`` (the process imports it: define it at the top level of a module)."""
        extra = {**settings_env(settings), **(env or {})}
        paths: list[str] = []
        if driver is not None:
            if isinstance(driver, str):
                extra["HUMANAV_MOTOR__DRIVER"] = driver
            else:
                spec, root = import_spec(driver)
                extra["HUMANAV_MOTOR__DRIVER"] = spec
                paths += [root] if root else []
        jobs: list[tuple[str, str | None]] = []
        for s in services:
            if isinstance(s, str):
                jobs.append((s, target))
            else:
                spec, root = import_spec(s)
                paths += [root] if root else []
                jobs.append((str(getattr(s, "name", s.__name__)), spec))
        if paths:
            old = extra.get("PYTHONPATH", self.stack.base_env.get("PYTHONPATH", os.environ.get("PYTHONPATH", "")))
            extra["PYTHONPATH"] = os.pathsep.join(dict.fromkeys([*paths, *([old] if old else [])]))
        children = []
        for name, tgt in jobs:
            self.allowed_exits.discard(name)
            self.stack.signalled.discard(name)
            children.append(self.stack.start_service(name, target=tgt, extra_env=extra))
            if name not in self.started:
                self.started.append(name)
        if wait:
            self.stack.wait_alive([n for n, _ in jobs], timeout=timeout)
        return children

    def restart(self, name: str, *, env: Mapping[str, str] | None = None, target: str | None = None) -> Child:
        self.stop(name)
        return self.start(name, env=env, target=target)[0]

    def stop(self, name: str, timeout: float = 5.0) -> int | None:
        """Stop a service (SIGTERM, then SIGKILL); its exit is then no failure. Returns its exit code."""
        self.allowed_exits.add(name)
        return self.stack.stop(name, timeout)

    def child(self, name: str) -> Child:
        return self.stack.children[name]

    def dead(self) -> list[Child]:
        """Started services that exited on their own (or were killed other than through the harness/stack)."""
        out = []
        for c in list(self.stack.children.values()):
            if c.name in self.allowed_exits or c.name in self.stack.signalled or c.alive():
                continue
            if c.name == "router" or c.proc.returncode != 0:
                out.append(c)
        return out

    def check_services(self) -> None:
        """Raise :class:`ServiceDied` (with its last log lines) if a started process has exited."""
        dead = self.dead()
        if dead:
            c = dead[0]
            if c.reader is not None:
                c.reader.join(1.0)  # its last lines
            where = f" (full log: {self.log_dir / (c.name + '.log')})" if self.log_dir else ""
            raise ServiceDied(f"{c.name} exited with code {c.proc.returncode} during the test{where}; last log lines:\n"
                              f"{c.log_tail()}")

    def alive(self, timeout: float = 0.5) -> list[str]:
        assert self.bus is not None
        return [self.keys.service_from_alive(k) for k in self.bus.alive(timeout=timeout)]

    def wait_gone(self, name: str, timeout: float = 5.0) -> float:
        """Seconds until ``name``'s liveliness token disappears."""
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout:
            if name not in self.alive(timeout=0.3):
                return time.monotonic() - t0
            time.sleep(0.02)
        raise HarnessTimeout(f"{name} still alive after {timeout} s")

    def logs(self, lines: int = 40) -> str:
        """The last ``lines`` of every process's output (router included)."""
        return "\n".join(f"--- {c.name} (exit {c.proc.returncode}) ---\n{c.log_tail(lines)}" if not c.alive()
                         else f"--- {c.name} ---\n{c.log_tail(lines)}" for c in self.stack.children.values())  # fmt: skip

    # ------------------------------------------------------------------ typed I/O
    # A test's inputs are published with congestion control BLOCK: on a loaded machine a DROP publisher (what
    # control traffic uses) sheds part of a burst before it leaves this process, and a test is about what the
    # services do with what they get, not about this process's send queue.
    def publisher(self, key: str, model: type[M]) -> TypedPublisher[M]:
        assert self.bus is not None, "harness not open"
        k = (key, model)
        if k not in self._pubs:
            self._pubs[k] = self.bus.publisher(key, model, drop=False)
        return self._pubs[k]

    def publish(self, key: str, msg: Message) -> None:
        self.publisher(key, type(msg)).put(msg)

    def publish_raw(self, key: str, payload: bytes) -> None:
        import zenoh

        assert self.bus is not None
        self.bus.session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)

    def collect(self, key: str, model: type[M], *, check_robot: bool = True) -> Collector[M]:
        """Every message on ``key`` from now on, decoded as ``model`` (undecodable ones counted)."""
        assert self.bus is not None, "harness not open"
        c: Collector[M] = Collector(key, model, check=self.check_services)
        robot, counters, topic = self.keys.robot_id, self.bus.counters, topic_of(key)

        def on_sample(sample: Any) -> None:
            try:
                msg = decode(sample.payload.to_bytes(), model)
                if check_robot and msg.robot_id != robot:
                    raise DecodeError(model.__name__, f"robot_id {msg.robot_id!r} is not {robot!r}")
            except DecodeError as exc:
                counters.inc(f"rejected.{topic}")
                c.add_undecodable(exc.reason)
                return
            except Exception as exc:  # noqa: BLE001 - never raise on zenoh's thread
                counters.inc(f"rejected.{topic}")
                c.add_undecodable(f"{type(exc).__name__}: {exc}")
                return
            counters.inc(f"received.{topic}")
            c.add(msg)

        self.bus.subscribe_raw(key, on_sample)
        return c

    def expect(
        self, key: str, model: type[M], pred: Callable[[M], bool] | None = None, timeout: float = 5.0
    ) -> M:
        """Subscribe and wait for the first matching message (:class:`HarnessTimeout` says what came instead)."""
        return self.collect(key, model).wait_for(pred, timeout)

    def status(self, service: str, timeout: float = 5.0, pred: Callable[[Any], bool] | None = None) -> Any:
        from shared.bus.messages import ServiceStatus

        return self.expect(self.keys.status(service), ServiceStatus, pred, timeout)

    def query(self, key: str, payload: bytes | Message, timeout: float = 5.0) -> list[bytes]:
        """The replies' payloads to a query of ``key`` (a queryable, e.g. ``keys.classify``)."""
        assert self.bus is not None
        data = encode(payload) if isinstance(payload, Message) else payload
        out = []
        for reply in self.bus.session.get(key, payload=data, timeout=timeout):
            if reply.ok is not None:
                out.append(reply.ok.payload.to_bytes())
        return out

    def replay(self, recording: str | Path, keys: Sequence[str] | None = None, *, rate: float = 0.0,
               start_s: float = 0.0, end_s: float | None = None, restamp: bool = True) -> Any:
        """Publish a recorded MCAP's messages (``humanav replay``'s rules, shared.bus.replay) into this
        harness's router and return the :class:`~shared.bus.replay.ReplayStats`. ``keys`` (relative to
        ``humanav/<robot>/``, wildcards allowed): which topics; default the inputs of the registered services
        started so far (their ``ServiceSpec.subscribes``). ``rate`` 0: as fast as possible (lossless),
        1: the recorded timing; stamps are moved to now unless ``restamp=False``."""
        from shared.bus.mcap_io import load_recording
        from shared.bus.replay import Replayer, ReplayError, select

        assert self.bus is not None, "harness not open"
        if keys is None:
            keys = self.input_topics()
            if not keys:
                raise ReplayError("no keys to replay: start a registered service first or pass keys=[...]")
        _info, msgs = load_recording(recording)
        sel = select(msgs, keys, start_s=start_s, end_s=end_s)
        if not sel.messages:
            raise ReplayError(f"{recording}: nothing to replay on {list(keys)} ({len(msgs)} messages; skipped: {sel.skipped})")
        return Replayer(sel.messages, rate=rate, restamp=restamp, robot=self.keys.robot_id, session=self.bus.session).run()

    def input_topics(self) -> list[str]:
        """The topics the registered services started so far subscribe to (relative to ``humanav/<robot>/``)."""
        from services import registry

        out: list[str] = []
        for name in self.started:
            spec = registry.BY_NAME.get(name)
            for attr, _model in spec.subscribes if spec else ():
                base, _, arg = attr.partition(":")
                if arg == "*" or base == "classify":
                    continue
                value = getattr(self.keys, base)
                key = value(arg) if arg else value
                topic = key.split("/", 2)[2]
                if topic not in out:
                    out.append(topic)
        return out


def wait_until(pred: Callable[[], bool], timeout: float = 5.0, interval: float = 0.02) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(interval)
    return pred()
