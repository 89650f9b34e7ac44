"""Replaying a recording onto the bus (``humanav replay``): the recorded payloads with their original
spacing ÷ ``rate``.

:func:`select` picks the messages (key patterns, a start offset, the keys never replayed) and
:class:`Replayer` publishes them: message i is put at ``t0 + (log_i − log_0) / rate`` (``rate`` 0: as fast
as possible; every put uses BLOCK congestion control, so a replay is lossless). By default each message is
*restamped*: every top-level ``*stamp_s`` field (``stamp_s``, ``odom_stamp_s``) is shifted by the same
amount, from the recorded time to the replay's, so that the receivers' freshness checks (old commands,
stale poses and confidences) see the message as new; ``restamp=False`` publishes the bytes unchanged.
``robot`` rewrites the key (``humanav/<new>/…``) and the ``robot_id`` field.

Never replayed: ``steering`` (only the controller steers: a replayed, restamped command must never reach a
motor bridge) and the queryable keys. ``heartbeat/*`` and ``status/*`` only when named in ``keys`` (a
replayed controller heartbeat would stand in for a controller that is not there).
"""

from __future__ import annotations

import re
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import msgpack

from shared.bus.catalog import robot_of_key, topic_of_key
from shared.bus.keys import PREFIX
from shared.bus.mcap_io import RecordedMessage

NEVER: tuple[str, ...] = ("steering", "record/snapshot", "classify", "pose/history")
ONLY_IF_NAMED: tuple[str, ...] = ("heartbeat/*", "status/*")


class ReplayError(ValueError):
    """A replay cannot be carried out as asked (unknown keys, bad rate …)."""


def _pattern(expr: str) -> re.Pattern[str]:
    """A key expression relative to ``humanav/<robot>/`` (``*`` one chunk, ``**`` any number) as a regex."""
    parts = []
    for chunk in expr.strip("/").split("/"):
        if chunk == "**":
            parts.append("(?:[^/]+(?:/[^/]+)*)?")
        else:
            parts.append("[^/]+".join(re.escape(p) for p in chunk.split("*")))
    return re.compile("^" + "/".join(parts).replace("/(?:[^/]+(?:/[^/]+)*)?", "(?:/[^/]+)*") + "$")


def topic_matches(topic: str, exprs: Iterable[str]) -> bool:
    return any(_pattern(e).match(topic) for e in exprs)


@dataclass
class Selection:
    messages: list[RecordedMessage]
    skipped: dict[str, int] = field(default_factory=dict)  # topic → messages not replayed (and why in the key)


def select(messages: Iterable[RecordedMessage], keys: Sequence[str] | None = None, *, start_s: float = 0.0,
           end_s: float | None = None) -> Selection:  # fmt: skip
    """The messages to replay: on topics matching ``keys`` (relative to ``humanav/<robot>/``; None = all),
    from ``start_s`` seconds after the recording's first message (to ``end_s``), minus those never replayed."""
    msgs = list(messages)
    if not msgs:
        return Selection([])
    t0 = msgs[0].log_ns
    lo = t0 + int(start_s * 1e9)
    hi = t0 + int(end_s * 1e9) if end_s is not None else None
    exprs = [k.split("/", 2)[2] if k.startswith(PREFIX + "/") and k.count("/") >= 2 else k for k in keys] if keys else None
    out: list[RecordedMessage] = []
    skipped: dict[str, int] = {}
    for m in msgs:
        topic = topic_of_key(m.key) or m.key
        if m.log_ns < lo or (hi is not None and m.log_ns > hi):
            continue
        why = None
        if topic_matches(topic, NEVER):
            why = "never replayed"
        elif exprs is not None and not topic_matches(topic, exprs):
            why = "not selected"
        elif exprs is None and topic_matches(topic, ONLY_IF_NAMED):
            why = "only when named"
        if why:
            k = f"{topic} ({why})"
            skipped[k] = skipped.get(k, 0) + 1
            continue
        out.append(m)
    if exprs is not None:
        for e in exprs:
            if topic_matches(e, NEVER):
                raise ReplayError(f"{e!r} is never replayed (only the controller steers; queryables are not topics)")
    return Selection(out, skipped)


def rewrite(data: bytes, *, shift_s: float | None, robot: str | None) -> bytes:
    """The payload with its ``*stamp_s`` fields shifted by ``shift_s`` and/or its ``robot_id`` replaced;
    the bytes unchanged when neither is asked or the payload is not a msgpack map."""
    if shift_s is None and robot is None:
        return data
    try:
        obj = msgpack.unpackb(data, raw=False, strict_map_key=False)
    except Exception:  # noqa: BLE001 - not msgpack: as it was
        return data
    if not isinstance(obj, dict):
        return data
    if shift_s is not None:
        for k, v in obj.items():
            if isinstance(k, str) and k.endswith("stamp_s") and isinstance(v, int | float) and v > 0:
                obj[k] = float(v) + shift_s
    if robot is not None and "robot_id" in obj:
        obj["robot_id"] = robot
    return msgpack.packb(obj, use_bin_type=True)


def retarget(key: str, robot: str | None) -> str:
    if robot is None:
        return key
    old = robot_of_key(key)
    return key if old is None else f"{PREFIX}/{robot}/{key.split('/', 2)[2]}"


def wait_until(target: float, stop: threading.Event | None = None, spin_s: float = 0.0015) -> None:
    """Sleep until ``spin_s`` before ``target`` (``time.perf_counter``), then spin: a sleep's wake-up comes a
    scheduler slice late on a busy machine, a spin does not (it costs the CPU of those last ``spin_s``). Under
    a real-time scheduling policy (``humanav replay --realtime``) a wake-up is punctual and ``spin_s`` can be 0."""
    while True:
        rem = target - time.perf_counter()
        if rem <= 0:
            return
        if rem > spin_s + 0.0005:
            if stop is not None:
                stop.wait(rem - spin_s)
                if stop.is_set():
                    return
            else:
                time.sleep(rem - spin_s)
        elif spin_s <= 0:
            time.sleep(rem)


@dataclass
class ReplayStats:
    sent: int = 0
    loops: int = 0
    seconds: float = 0.0
    late_ms: list[float] = field(default_factory=list)  # put time − scheduled time, per message (rate > 0)

    def summary(self) -> dict[str, Any]:
        import numpy as np

        late = np.array(self.late_ms) if self.late_ms else np.zeros(0)
        return {"sent": self.sent, "loops": self.loops, "seconds": round(self.seconds, 3),
                "late_p50_ms": round(float(np.percentile(late, 50)), 4) if len(late) else None,
                "late_p99_ms": round(float(np.percentile(late, 99)), 4) if len(late) else None,
                "late_max_ms": round(float(late.max()), 4) if len(late) else None}  # fmt: skip


class Replayer:
    """Publishes a :class:`Selection` through ``put(key, payload)`` (a zenoh session's publishers by default)."""

    def __init__(self, messages: Sequence[RecordedMessage], *, rate: float = 1.0, restamp: bool = True,
                 robot: str | None = None, loop: bool = False, put: Callable[[str, bytes], None] | None = None,
                 session: Any = None, spin_s: float = 0.0015) -> None:  # fmt: skip
        if rate < 0:
            raise ReplayError(f"rate must be ≥ 0 (0 = as fast as possible), not {rate}")
        if put is None and session is None:
            raise ReplayError("a replay needs a session or a put function")
        self.messages = list(messages)
        self.rate = rate
        self.restamp = restamp
        self.robot = robot
        self.loop = loop
        self.spin_s = spin_s
        self._session = session
        self._pubs: dict[str, Any] = {}
        self._put = put or self._session_put
        self.stats = ReplayStats()

    def _session_put(self, key: str, data: bytes) -> None:
        pub = self._pubs.get(key)
        if pub is None:
            import zenoh

            pub = self._pubs[key] = self._session.declare_publisher(
                key, congestion_control=zenoh.CongestionControl.BLOCK, express=True)
        pub.put(data)

    def close(self) -> None:
        for p in self._pubs.values():
            try:
                p.undeclare()
            except Exception:  # noqa: BLE001
                pass
        self._pubs.clear()

    def run(self, stop: threading.Event | None = None) -> ReplayStats:
        stop = stop or threading.Event()
        st = self.stats
        started = time.perf_counter()
        try:
            while not stop.is_set() and self.messages:
                self._once(stop)
                if stop.is_set():
                    break
                st.loops += 1  # loops played to the end
                if not self.loop:
                    break
        finally:
            st.seconds = time.perf_counter() - started
            self.close()
        return st

    def _once(self, stop: threading.Event) -> None:
        st = self.stats
        base = self.messages[0].log_ns
        t0 = time.perf_counter() + 0.005
        wall0 = time.time() + 0.005
        rate = self.rate
        for m in self.messages:
            if stop.is_set():
                return
            key = retarget(m.key, self.robot)
            if rate > 0:
                offset = (m.log_ns - base) / 1e9 / rate
                target = t0 + offset
                shift = (wall0 + offset) - m.log_ns / 1e9 if self.restamp else None
                data = rewrite(m.data, shift_s=shift, robot=self.robot)
                wait_until(target, stop, self.spin_s)
                self._put(key, data)
                st.late_ms.append((time.perf_counter() - target) * 1e3)
            else:
                shift = time.time() - m.log_ns / 1e9 if self.restamp else None
                self._put(key, rewrite(m.data, shift_s=shift, robot=self.robot))
            st.sent += 1
