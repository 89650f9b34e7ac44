"""The Zenoh bus: sessions from config, typed publish/subscribe, liveliness.

Defaults (``bus`` settings): client mode to a router at ``tcp/127.0.0.1:7447``,
multicast scouting off, explicit (empty) listen endpoints: nothing binds a
non-loopback address unless a config file or setting says so. Peer mode (``bus.topology=peer``,
set per service by the launcher): gossip scouting through the router, the session's own listen
endpoint, and ``bus.peer_users_file`` as the dictionary every peer opening a link to it must pass. A json5 file under
``deploy/zenoh/`` (``bus.config_file``) is the base configuration; settings override it.

Typed helpers: :meth:`Bus.publisher` returns a :class:`TypedPublisher` (``put(model)``);
:meth:`Bus.subscribe` decodes every sample into a model and calls back with it; bad
input is counted (``rejected.<topic>``), logged once per burst, and dropped.

Sessions: use :func:`open_bus` as a context manager so the session closes on any exit
(a process with callback subscribers hangs at exit otherwise). Never fork after a
session is open (use the ``spawn`` start method).
"""

from __future__ import annotations

import contextlib
import json
import logging
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, Generic, TypeVar

import zenoh

from shared.bus.keys import Keys
from shared.bus.messages import DecodeError, Message, decode, encode
from shared.settings import REPO_ROOT, BusSettings, get_settings

log = logging.getLogger("humanav.bus")

M = TypeVar("M", bound=Message)

LOOPBACK_HOSTS = {"127.0.0.1", "localhost", "::1", "[::1]"}


class BusError(RuntimeError):
    """The bus cannot be configured or opened."""


def endpoint_host(endpoint: str) -> str:
    """``tcp/127.0.0.1:7447`` → ``127.0.0.1``; ``tcp/[::1]:7447`` → ``[::1]``."""
    body = endpoint.split("/", 1)[1] if "/" in endpoint else endpoint
    body = body.split("#", 1)[0].split("?", 1)[0]
    if body.startswith("["):
        return body[: body.index("]") + 1]
    return body.rsplit(":", 1)[0]


def is_loopback_endpoint(endpoint: str) -> bool:
    host = endpoint_host(endpoint)
    return host in LOOPBACK_HOSTS or host.startswith("127.")


def resolve_config_file(path: str | None) -> Path | None:
    if not path:
        return None
    p = Path(path)
    if not p.is_absolute() and not p.exists():
        p = REPO_ROOT / path
    if not p.is_file():
        raise BusError(f"zenoh config file {path} not found")
    return p


def make_config(
    bus: BusSettings | None = None,
    *,
    mode: str | None = None,
    connect: list[str] | None = None,
    listen: list[str] | None = None,
    config_file: str | None = None,
) -> zenoh.Config:
    """Build a zenoh.Config: the json5 file (if any) as base, then settings, then arguments."""
    bus = bus or get_settings().bus
    path = resolve_config_file(config_file if config_file is not None else bus.config_file)
    try:
        cfg = zenoh.Config.from_file(str(path)) if path else zenoh.Config()
    except Exception as exc:  # noqa: BLE001
        raise BusError(f"cannot load zenoh config {path}: {exc}") from exc
    mode = mode or bus.mode
    if connect is None:
        # a router connects to nothing unless told (router-to-router set-ups configure it)
        connect = bus.connect if mode != "router" else []
    listen = listen if listen is not None else bus.listen

    def put(key: str, value: Any) -> None:
        try:
            cfg.insert_json5(key, json.dumps(value))
        except Exception as exc:  # noqa: BLE001
            raise BusError(f"zenoh config {key}={value!r}: {exc}") from exc

    put("mode", mode)
    if path is None or connect:
        put("connect/endpoints", connect)
    if path is None or listen:
        put("listen/endpoints", listen)
    put("scouting/multicast/enabled", False)
    if mode in ("client", "peer"):
        # keep trying the router instead of failing at start-up (ordering, router restarts)
        put("connect/exit_on_failure", {"client": False, "peer": False, "router": False})
        put("connect/timeout_ms", {"client": 0, "peer": -1, "router": -1})
        put("connect/retry", {"period_init_ms": 200, "period_max_ms": 1000, "period_increase_factor": 1.5})
    if mode == "peer":
        # the router gossips the other peers' (explicit, loopback) listen endpoints; peers link to them directly
        put("scouting/gossip/enabled", True)
        if bus.peer_users_file:
            users = resolve_config_file(bus.peer_users_file)
            put("transport/auth/usrpwd/dictionary_file", str(users))
        elif bus.user:
            # zenoh then refuses every authenticated peer opening a link to it: no direct link would come up
            raise BusError("peer mode with a bus.user needs bus.peer_users_file (the control-chain users' dictionary)")
    if bus.user and bus.password:
        put("transport/auth/usrpwd/user", bus.user)
        put("transport/auth/usrpwd/password", bus.password)
    return cfg


def config_endpoints(cfg: zenoh.Config) -> dict[str, list[str]]:
    """The listen/connect endpoints a config will use (for loopback checks)."""
    data = json.loads(cfg.get_json("listen/endpoints") or "[]")
    conn = json.loads(cfg.get_json("connect/endpoints") or "[]")

    def flat(v: Any) -> list[str]:
        if isinstance(v, dict):
            return [e for vals in v.values() for e in vals]
        return list(v)

    return {"listen": flat(data), "connect": flat(conn)}


class Counters:
    """Thread-safe named counters (received / dropped / rejected …)."""

    def __init__(self) -> None:
        self._c: Counter[str] = Counter()
        self._lock = threading.Lock()

    def inc(self, name: str, n: int = 1) -> None:
        with self._lock:
            self._c[name] += n

    def get(self, name: str) -> int:
        with self._lock:
            return self._c[name]

    def snapshot(self) -> dict[str, int]:
        with self._lock:
            return dict(self._c)

    def total(self, prefix: str) -> int:
        with self._lock:
            return sum(v for k, v in self._c.items() if k.startswith(prefix))


class _BurstLogger:
    """Log the first bad message of a burst, then a summary at most every ``period`` seconds."""

    def __init__(self, logger: logging.Logger, period: float = 5.0) -> None:
        self.log = logger
        self.period = period
        self._last = 0.0
        self._suppressed = 0
        self._lock = threading.Lock()

    def __call__(self, msg: str) -> None:
        now = time.monotonic()
        with self._lock:
            if now - self._last >= self.period:
                extra = f" ({self._suppressed} more since last report)" if self._suppressed else ""
                self.log.warning("%s%s", msg, extra)
                self._last = now
                self._suppressed = 0
            else:
                self._suppressed += 1


class TypedPublisher(Generic[M]):
    def __init__(self, pub: zenoh.Publisher, model: type[M], counters: Counters, topic: str) -> None:
        self._pub = pub
        self.model = model
        self._counters = counters
        self._topic = topic

    def put(self, msg: M) -> None:
        if not isinstance(msg, self.model):
            raise TypeError(f"publisher for {self.model.__name__} got {type(msg).__name__}")
        self._pub.put(encode(msg))
        self._counters.inc(f"sent.{self._topic}")

    def put_raw(self, payload: bytes) -> None:
        """Publish raw bytes (fuzzing and tests only)."""
        self._pub.put(payload)

    def undeclare(self) -> None:
        with contextlib.suppress(Exception):
            self._pub.undeclare()


def topic_of(key: str) -> str:
    """Counter name for a key: ``humanav/walker1/controller/diag`` → ``controller/diag``."""
    parts = key.split("/", 2)
    return parts[2] if len(parts) == 3 else key


class Bus:
    """Typed helpers over one open zenoh session."""

    def __init__(self, session: zenoh.Session, keys: Keys, counters: Counters | None = None) -> None:
        self.session = session
        self.keys = keys
        self.counters = counters or Counters()
        self._bad = _BurstLogger(log)
        self._decls: list[Any] = []

    def publisher(
        self, key: str, model: type[M], *, drop: bool = True, priority: zenoh.Priority | None = None, express: bool = True
    ) -> TypedPublisher[M]:
        """Typed publisher. Control traffic uses DROP congestion control (never stalls)."""
        pub = self.session.declare_publisher(
            key,
            congestion_control=zenoh.CongestionControl.DROP if drop else zenoh.CongestionControl.BLOCK,
            priority=priority,
            express=express,
        )
        tp = TypedPublisher(pub, model, self.counters, topic_of(key))
        self._decls.append(tp)
        return tp

    def subscribe(
        self,
        key: str,
        model: type[M],
        callback: Callable[[M], None],
        *,
        check_robot: bool = True,
    ) -> zenoh.Subscriber:
        """Subscribe with decoding; bad payloads are counted as ``rejected.<topic>`` and dropped."""
        topic = topic_of(key)
        robot = self.keys.robot_id

        def on_sample(sample: zenoh.Sample) -> None:
            try:
                payload = sample.payload.to_bytes()
                msg = decode(payload, model)
                if check_robot and msg.robot_id != robot:
                    raise DecodeError(model.__name__, f"robot_id {msg.robot_id!r} is not {robot!r}")
            except DecodeError as exc:
                self.counters.inc(f"rejected.{topic}")
                self._bad(f"dropped bad message on {sample.key_expr}: {exc.reason}")
                return
            except Exception as exc:  # noqa: BLE001 - never let bad input kill the process
                self.counters.inc(f"rejected.{topic}")
                self._bad(f"dropped message on {sample.key_expr}: {type(exc).__name__}: {exc}")
                return
            self.counters.inc(f"received.{topic}")
            try:
                callback(msg)
            except Exception:  # noqa: BLE001
                self.counters.inc(f"errors.{topic}")
                log.exception("handler for %s failed", key)

        sub = self.session.declare_subscriber(key, on_sample)
        self._decls.append(sub)
        return sub

    def subscribe_raw(self, key: str, callback: Callable[[zenoh.Sample], None]) -> zenoh.Subscriber:
        """A subscriber that hands the callback every sample undecoded (the recorder); undeclared with the bus.
        The callback must not raise and must not block (it runs on zenoh's thread)."""
        sub = self.session.declare_subscriber(key, callback)
        self._decls.append(sub)
        return sub

    def queryable(self, key: str, callback: Callable[[zenoh.Query], None]) -> zenoh.Queryable:
        """Declare a queryable that is undeclared with the bus; the callback answers each query."""
        q = self.session.declare_queryable(key, callback)
        self._decls.append(q)
        return q

    def liveliness_token(self, key: str) -> zenoh.LivelinessToken:
        tok = self.session.liveliness().declare_token(key)
        self._decls.append(tok)
        return tok

    def watch_liveliness(self, key_expr: str, callback: Callable[[str, bool], None]) -> zenoh.Subscriber:
        """callback(key, alive) on token appearance (alive=True) / disappearance (False); with history."""

        def on_sample(sample: zenoh.Sample) -> None:
            try:
                callback(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)
            except Exception:  # noqa: BLE001
                log.exception("liveliness callback failed")

        sub = self.session.liveliness().declare_subscriber(key_expr, on_sample, history=True)
        self._decls.append(sub)
        return sub

    def alive(self, key_expr: str | None = None, timeout: float = 1.0) -> list[str]:
        """Keys of the liveliness tokens currently present."""
        key_expr = key_expr or self.keys.alive_all
        out = []
        for reply in self.session.liveliness().get(key_expr, timeout=timeout):
            with contextlib.suppress(Exception):
                out.append(str(reply.ok.key_expr))
        return sorted(set(out))

    def close(self) -> None:
        for d in reversed(self._decls):
            with contextlib.suppress(Exception):
                d.undeclare()
        self._decls.clear()


def open_session(cfg: zenoh.Config, *, wait_s: float = 0.0, stop: threading.Event | None = None) -> zenoh.Session:
    """Open a session; a client retries for up to ``wait_s`` seconds while the router is not up."""
    deadline = time.monotonic() + wait_s
    delay = 0.05
    while True:
        try:
            return zenoh.open(cfg)
        except Exception as exc:  # noqa: BLE001
            if time.monotonic() >= deadline or (stop is not None and stop.is_set()):
                raise BusError(f"cannot open zenoh session (is the router running?): {exc}") from exc
            log.info("router not reachable yet, retrying: %s", exc)
            time.sleep(delay)
            delay = min(delay * 2, 0.5)


@contextlib.contextmanager
def open_bus(
    bus_settings: BusSettings | None = None,
    *,
    keys: Keys | None = None,
    counters: Counters | None = None,
    wait_s: float = 0.0,
    **config_overrides: Any,
) -> Iterator[Bus]:
    """Open a session (closed on exit, whatever happens) and yield a :class:`Bus`."""
    bus_settings = bus_settings or get_settings().bus
    session = open_session(make_config(bus_settings, **config_overrides), wait_s=wait_s)
    b = Bus(session, keys or Keys(bus_settings.robot_id), counters)
    try:
        yield b
    finally:
        b.close()
        with contextlib.suppress(Exception):
            session.close()
