"""Pub/sub test harness: a router on a free loopback port, real service processes, typed I/O.

    with Harness() as h:
        h.start("motor-bridge", env={"HUMANAV_MOTOR__DRIVER": "null"})
        h.publish(h.keys.steering, SteeringCommand(...))
        state = h.expect(h.keys.motor_state, MotorState, lambda m: m.state == "ok", timeout=2)

The pytest fixture ``harness`` (tests/conftest.py) yields one per test. Everything binds
127.0.0.1 only: the router listens on ``tcp/127.0.0.1:<free port>``, services are clients.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, Generic, TypeVar

from services.launcher import Child, Stack
from shared.bus.keys import Keys
from shared.bus.messages import Message
from shared.bus.session import Bus, TypedPublisher, open_bus
from shared.settings import BusSettings

M = TypeVar("M", bound=Message)


class HarnessTimeout(AssertionError):
    """An awaited message did not arrive in time."""


class Collector(Generic[M]):
    """Collects every decoded message on a key (thread-safe)."""

    def __init__(self) -> None:
        self.items: list[tuple[float, M]] = []
        self._lock = threading.Lock()
        self._cv = threading.Condition(self._lock)

    def add(self, m: M) -> None:
        with self._cv:
            self.items.append((time.time(), m))
            self._cv.notify_all()

    @property
    def messages(self) -> list[M]:
        with self._lock:
            return [m for _, m in self.items]

    def clear(self) -> None:
        with self._lock:
            self.items.clear()

    def wait_for(self, pred: Callable[[M], bool] | None = None, timeout: float = 5.0, *, since: int = 0) -> M:
        deadline = time.monotonic() + timeout
        with self._cv:
            i = since
            while True:
                while i < len(self.items):
                    m = self.items[i][1]
                    i += 1
                    if pred is None or pred(m):
                        return m
                left = deadline - time.monotonic()
                if left <= 0:
                    raise HarnessTimeout(f"no matching message within {timeout} s ({len(self.items)} seen)")
                self._cv.wait(left)


class Harness:
    def __init__(
        self,
        *,
        robot_id: str = "walker1",
        env: Mapping[str, str] | None = None,
        log_dir: Path | None = None,
        stream: Any = None,
    ) -> None:
        self.stack = Stack(robot_id=robot_id, env=env, log_dir=log_dir, stream=stream)
        self.keys = Keys(robot_id)
        self._bus_cm: Any = None
        self.bus: Bus | None = None
        self._pubs: dict[tuple[str, type], TypedPublisher[Any]] = {}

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
        *names: str,
        env: Mapping[str, str] | None = None,
        target: str | None = None,
        wait: bool = True,
        timeout: float = 60.0,
    ) -> list[Child]:
        children = [self.stack.start_service(n, target=target, extra_env=env) for n in names]
        if wait:
            self.stack.wait_alive(names, timeout=timeout)
        return children

    def restart(self, name: str, *, env: Mapping[str, str] | None = None, target: str | None = None) -> Child:
        self.stack.stop(name)
        return self.start(name, env=env, target=target)[0]

    def child(self, name: str) -> Child:
        return self.stack.children[name]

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

    # ------------------------------------------------------------------ typed I/O
    def publisher(self, key: str, model: type[M]) -> TypedPublisher[M]:
        assert self.bus is not None, "harness not open"
        k = (key, model)
        if k not in self._pubs:
            self._pubs[k] = self.bus.publisher(key, model)
        return self._pubs[k]

    def publish(self, key: str, msg: Message) -> None:
        self.publisher(key, type(msg)).put(msg)

    def publish_raw(self, key: str, payload: bytes) -> None:
        assert self.bus is not None
        self.bus.session.put(key, payload)

    def collect(self, key: str, model: type[M], *, check_robot: bool = True) -> Collector[M]:
        assert self.bus is not None
        c: Collector[M] = Collector()
        self.bus.subscribe(key, model, c.add, check_robot=check_robot)
        return c

    def expect(
        self, key: str, model: type[M], pred: Callable[[M], bool] | None = None, timeout: float = 5.0
    ) -> M:
        """Subscribe and wait for the first matching message."""
        return self.collect(key, model).wait_for(pred, timeout)

    def status(self, service: str, timeout: float = 5.0, pred: Callable[[Any], bool] | None = None) -> Any:
        from shared.bus.messages import ServiceStatus

        return self.expect(self.keys.status(service), ServiceStatus, pred, timeout)

    def query(self, key: str, payload: bytes, timeout: float = 5.0) -> list[bytes]:
        assert self.bus is not None
        out = []
        for reply in self.bus.session.get(key, payload=payload, timeout=timeout):
            if reply.ok is not None:
                out.append(reply.ok.payload.to_bytes())
        return out


def wait_until(pred: Callable[[], bool], timeout: float = 5.0, interval: float = 0.02) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(interval)
    return pred()
