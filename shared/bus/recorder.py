"""The recorder's core, without the bus: samples in, rolling MCAP files and incident snapshots out.

:meth:`RecorderCore.offer` is what a subscriber callback calls: it stamps the sample with its
per-channel sequence number and appends it to a bounded queue, never waiting (a full queue drops the
sample and counts it, so the bus is never blocked). One writer thread drains the queue: it writes every
sample to the current file (a new one after ``record.split_bytes`` or ``record.split_s``; the oldest
deleted beyond ``record.max_total_bytes``), closes a chunk at least every ``record.chunk_s``, keeps the
last ``record.snapshot_s`` seconds in a ring buffer and watches for incidents: the controller's mode
leaving ``guiding`` for ``disengaged`` or ``degraded``, the motor bridge's state leaving ``ok`` for
``stale`` or ``fault``. An incident (or :meth:`RecorderCore.snapshot`, the API's request) writes the ring
buffer to ``snapshots/`` in a thread of its own, under a temporary name renamed when complete.

Files: ``<dir>/<robot>-<UTC time>.mcap`` and ``<dir>/snapshots/<robot>-<UTC time>-<reason>.mcap``.
"""

from __future__ import annotations

import contextlib
import logging
import re
import struct
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import msgpack

from shared.bus.mcap_io import RecordingWriter, is_complete, recover

log = logging.getLogger("humanav.recorder")

SNAPSHOT_DIR = "snapshots"
_SAFE = re.compile(r"[^A-Za-z0-9_.\-]+")


_STAMP_KEY = b"\xa7stamp_s\xcb"  # msgpack: the 7-character key, then a float64
_F64 = struct.Struct(">d")


def publish_stamp_ns(payload: bytes, default: int) -> int:
    """The message's own ``stamp_s`` (ns), read from the head of its msgpack map (humanav messages put
    ``schema``, ``robot_id``, ``stamp_s`` first); ``default`` when it has none."""
    i = payload.find(_STAMP_KEY, 0, 128)
    if i >= 0 and len(payload) >= i + 17:
        v = _F64.unpack_from(payload, i + 9)[0]
        return int(v * 1e9) if 0 <= v < 1e11 else default
    try:
        up = msgpack.Unpacker(raw=False, max_buffer_size=max(len(payload), 1))
        up.feed(payload)
        n = up.read_map_header()
        for _ in range(min(n, 4)):
            k = up.unpack()
            if k == "stamp_s":
                v = up.unpack()
                return int(v * 1e9) if isinstance(v, int | float) and v >= 0 and v < 1e11 else default
            up.skip()
    except Exception:  # noqa: BLE001 - not a humanav message: the receive time stands in
        pass
    return default


def utc_name(t_ns: int) -> str:
    t = t_ns / 1e9
    return time.strftime("%Y%m%dT%H%M%S", time.gmtime(t)) + f"{int(t_ns % 1_000_000_000 / 1_000_000):03d}Z"


class Sample(NamedTuple):
    """One recorded sample (kept as a plain tuple on the hot path: log_ns, key, data, seq, publish_ns)."""

    log_ns: int
    key: str
    data: bytes
    seq: int
    publish_ns: int = 0


class _Request:
    def __init__(self, reason: str, note: str) -> None:
        self.reason, self.note = reason, note
        self.done = threading.Event()
        self.result: SnapshotInfo | None = None


@dataclass
class SnapshotInfo:
    path: Path
    messages: int
    start_ns: int
    end_ns: int
    reason: str


class RecorderCore:
    """See the module docstring. ``cfg`` is a :class:`shared.settings.RecordSettings`."""

    def __init__(self, cfg: Any, out_dir: str | Path, robot_id: str, *, metadata: Mapping[str, Mapping[str, str]] | None = None,
                 counters: Any = None, clock_ns: Callable[[], int] = time.time_ns) -> None:  # fmt: skip
        self.cfg = cfg
        self.dir = Path(out_dir)
        self.snap_dir = self.dir / SNAPSHOT_DIR
        self.robot_id = robot_id
        self.metadata = {k: dict(v) for k, v in (metadata or {}).items()}
        self.counters = counters
        self.clock_ns = clock_ns
        self._q: deque[tuple[int, str, bytes, int]] = deque()
        self._lock = threading.Lock()
        self._seq: dict[str, int] = {}
        self.offered = 0
        self.dropped = 0
        self.written = 0
        self._ring: deque[Sample] = deque()
        self._ring_bytes = 0
        self._ring_s = float(cfg.snapshot_s)
        self._file: RecordingWriter | None = None
        self._file_started = 0.0
        self._last_flush = 0.0
        self._modes: dict[str, str] = {}
        self._last_snapshot: dict[str, float] = {}
        self.snapshots: list[SnapshotInfo] = []
        self._snap_q: deque[tuple[SnapshotInfo, list[Sample], str, int]] = deque()
        self._requests: deque[_Request] = deque()
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._thread: threading.Thread | None = None
        self._snap_thread: threading.Thread | None = None
        self._snap_wake = threading.Event()
        self.files: list[Path] = []
        self.error: str | None = None

    # ------------------------------------------------------------------ input (subscriber callbacks)
    def offer(self, key: str, data: bytes, log_ns: int | None = None) -> bool:
        """Queue one sample; False (counted as dropped) when the queue is full. Never blocks."""
        t = self.clock_ns() if log_ns is None else log_ns
        with self._lock:
            seq = self._seq.get(key, 0) + 1
            self._seq[key] = seq
            self.offered += 1
            if len(self._q) >= self.cfg.queue_max:
                self.dropped += 1
                if self.counters is not None:
                    self.counters.inc("dropped")
                return False
            self._q.append((t, key, data, seq))
        return True

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> RecorderCore:
        self.dir.mkdir(parents=True, exist_ok=True)
        self.snap_dir.mkdir(parents=True, exist_ok=True)
        self.recover_leftovers()
        self._thread = threading.Thread(target=self._run, name="recorder-writer", daemon=True)
        self._thread.start()
        self._snap_thread = threading.Thread(target=self._run_snapshots, name="recorder-snapshots", daemon=True)
        self._snap_thread.start()
        return self

    def stop(self, timeout: float = 10.0) -> None:
        """Write what is queued, close the file (with its summary) and finish pending snapshots."""
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout)
        self._snap_wake.set()
        if self._snap_thread is not None:
            self._snap_thread.join(timeout)

    def recover_leftovers(self) -> list[dict[str, Any]]:
        """Complete the files a killed recorder left without a footer (kept under their names)."""
        out = []
        for p in sorted([*self.dir.glob("*.mcap"), *self.snap_dir.glob("*.mcap")]):
            if is_complete(p):
                continue
            try:
                out.append(recover(p, compression=self.cfg.compression))
                log.warning("completed %s (left incomplete by an unclean stop): %d messages", p, out[-1]["messages"])
            except Exception as exc:  # noqa: BLE001 - an unreadable leftover is renamed, never in the way
                log.error("cannot complete %s: %s; renamed to .broken", p, exc)
                with contextlib.suppress(OSError):
                    p.rename(p.with_suffix(".mcap.broken"))
        return out

    # ------------------------------------------------------------------ writer thread
    def _run(self) -> None:
        try:
            while True:
                self._wake.wait(0.05)  # batches of ~50 ms: the cost per sample, not per wake-up
                self._wake.clear()
                stopping = self._stop.is_set()
                self._drain()
                self._answer_requests()
                self._housekeeping()
                if stopping:
                    self._drain()
                    break
        except Exception as exc:  # noqa: BLE001 - reported in the status; the service stays up
            self.error = f"{type(exc).__name__}: {exc}"
            log.exception("recorder writer failed")
        finally:
            self._close_file()

    def _drain(self) -> None:
        q = self._q
        continuous = self.cfg.continuous
        ring = self._ring_s > 0
        stamp = publish_stamp_ns
        while q:
            with self._lock:
                batch = list(q)
                q.clear()
            rows = [Sample(s[0], s[1], s[2], s[3], stamp(s[2], s[0])) for s in batch]
            if continuous:
                self._current_file(rows[0].log_ns).write_batch([(k, d, t, p, n) for t, k, d, n, p in rows])
            self.written += len(rows)
            for r in rows:
                if ring:
                    self._remember(r)
                k = r[1]
                if k.endswith(("/controller/diag", "/motor/state")):
                    self._watch(r)
            if self.counters is not None:
                self.counters.inc("recorded", len(rows))

    def _housekeeping(self) -> None:
        f = self._file
        now = time.monotonic()
        if f is None:
            return
        if now - self._last_flush >= self.cfg.chunk_s:
            f.flush()
            self._last_flush = now
        if f.bytes_written >= self.cfg.split_bytes or now - self._file_started >= self.cfg.split_s:
            self._close_file()

    def _current_file(self, t_ns: int) -> RecordingWriter:
        f = self._file
        if f is not None:
            return f
        path = self.dir / f"{self.robot_id}-{utc_name(t_ns)}.mcap"
        meta = {**self.metadata, "file": {"index": str(len(self.files)), "opened_utc": utc_name(t_ns)}}
        f = self._file = RecordingWriter(path, compression=self.cfg.compression, chunk_bytes=self.cfg.chunk_bytes,
                                         metadata=meta)  # fmt: skip
        self.files.append(path)
        self._file_started = self._last_flush = time.monotonic()
        if self.counters is not None:
            self.counters.inc("files")
        self._retain()
        return f

    def _close_file(self) -> None:
        f = self._file
        if f is None:
            return
        self._file = None
        with self._lock:
            dropped = self.dropped
        f.add_metadata("closed", {"messages": str(f.messages), "dropped_so_far": str(dropped)})
        f.close()

    def _retain(self) -> None:
        """Delete the oldest continuous recordings while their total exceeds ``record.max_total_bytes``
        (never the one being written)."""
        current = self._file.path if self._file is not None else None
        files = sorted((p for p in self.dir.glob(f"{self.robot_id}-*.mcap") if p != current), key=lambda p: p.name)
        sizes = {p: p.stat().st_size for p in files}
        total = sum(sizes.values())
        for p in files:
            if total <= self.cfg.max_total_bytes:
                break
            with contextlib.suppress(OSError):
                p.unlink()
                total -= sizes[p]
                if self.counters is not None:
                    self.counters.inc("files.deleted")

    # ------------------------------------------------------------------ ring buffer and incidents
    def _remember(self, s: Sample) -> None:
        r = self._ring
        r.append(s)
        self._ring_bytes += len(s.data)
        horizon = s.log_ns - int(self._ring_s * 1e9)
        while r and (r[0].log_ns < horizon or self._ring_bytes > self.cfg.snapshot_max_bytes):
            self._ring_bytes -= len(r.popleft().data)

    def _watch(self, s: Sample) -> None:
        """Incidents: a transition out of the healthy state (controller guiding, motor bridge ok). Only the one
        field is read (msgpack, no model validation: the recorder is not the message's consumer)."""
        diag = s.key.endswith("/controller/diag")
        field, healthy, bad = ("mode", "guiding", ("disengaged", "degraded")) if diag else ("state", "ok", ("stale", "fault"))
        try:
            state = msgpack.unpackb(s.data, raw=False, strict_map_key=False).get(field)
        except Exception:  # noqa: BLE001 - not a message: not an incident either
            return
        if not isinstance(state, str):
            return
        topic = "controller/diag" if diag else "motor/state"
        prev = self._modes.get(topic)
        self._modes[topic] = state
        if prev == healthy and state in bad:
            self._trigger(state, f"{topic}: {prev} → {state}", s.log_ns, automatic=True)

    def _trigger(self, reason: str, note: str, t_ns: int, *, automatic: bool) -> SnapshotInfo | None:
        cfg = self.cfg
        if self._ring_s <= 0 or reason not in cfg.snapshot_on:
            return None
        now = time.monotonic()
        if automatic and now - self._last_snapshot.get(reason, -1e9) < cfg.snapshot_min_interval_s:
            if self.counters is not None:
                self.counters.inc(f"snapshots.suppressed.{reason}")
            return None
        self._last_snapshot[reason] = now
        return self._queue_snapshot(list(self._ring), reason, note, t_ns)

    def _queue_snapshot(self, samples: list[Sample], reason: str, note: str, t_ns: int) -> SnapshotInfo:
        name = f"{self.robot_id}-{utc_name(t_ns)}-{_SAFE.sub('_', reason)[:40]}.mcap"
        info = SnapshotInfo(self.snap_dir / name, len(samples), samples[0].log_ns if samples else t_ns,
                            samples[-1].log_ns if samples else t_ns, reason)  # fmt: skip
        self._snap_q.append((info, samples, note, t_ns))
        self.snapshots.append(info)
        self._snap_wake.set()
        if self.counters is not None:
            self.counters.inc(f"snapshots.{reason}")
        return info

    def snapshot(self, reason: str = "api", note: str = "", timeout: float = 2.0) -> SnapshotInfo:
        """Write the ring buffer now (the API's request): the writer thread takes the buffer once it has
        drained what is queued; returns the file it will be (written in the background, complete under that
        name). Raises ValueError when snapshots are off, TimeoutError when the writer does not answer."""
        if self._ring_s <= 0:
            raise ValueError("snapshots are off (record.snapshot_s = 0)")
        if "api" not in self.cfg.snapshot_on:
            raise ValueError("snapshots on request are off (record.snapshot_on has no 'api')")
        req = _Request(reason, note)
        self._requests.append(req)
        self._wake.set()
        if not req.done.wait(timeout) or req.result is None:
            raise TimeoutError(f"the recorder's writer did not take the snapshot within {timeout} s")
        return req.result

    def _answer_requests(self) -> None:
        while self._requests:
            req = self._requests.popleft()
            req.result = self._queue_snapshot(list(self._ring), req.reason, req.note, self.clock_ns())
            req.done.set()

    def _run_snapshots(self) -> None:
        while True:
            self._snap_wake.wait(0.2)
            self._snap_wake.clear()
            while self._snap_q:
                info, samples, note, t_ns = self._snap_q.popleft()
                try:
                    self._write_snapshot(info.path, samples, info.reason, note, t_ns)
                except Exception as exc:  # noqa: BLE001 - counted and logged, recording goes on
                    log.error("snapshot %s failed: %s", info.path, exc)
                    if self.counters is not None:
                        self.counters.inc("snapshots.failed")
            if self._stop.is_set() and not self._snap_q and (self._thread is None or not self._thread.is_alive()):
                return

    def _write_snapshot(self, path: Path, samples: list[Sample], reason: str, note: str, t_ns: int) -> None:
        import os

        tmp = path.with_name(path.name + ".tmp")
        meta = {**self.metadata, "snapshot": {"reason": reason, "note": note, "trigger_utc": utc_name(t_ns),
                                              "seconds": str(self._ring_s), "messages": str(len(samples))}}  # fmt: skip
        w = RecordingWriter(tmp, compression=self.cfg.compression, chunk_bytes=self.cfg.chunk_bytes, metadata=meta)
        try:
            w.write_batch([(s.key, s.data, s.log_ns, s.publish_ns, s.seq) for s in samples])
        finally:
            w.close()
        os.replace(tmp, path)
        log.info("snapshot %s: %d messages (%s)", path, len(samples), reason)
        snaps = sorted(self.snap_dir.glob("*.mcap"), key=lambda p: p.name)
        for old in snaps[: max(0, len(snaps) - self.cfg.max_snapshots)]:
            with contextlib.suppress(OSError):
                old.unlink()

    # ------------------------------------------------------------------ status
    def info(self) -> dict[str, str]:
        with self._lock:
            queued, dropped, offered = len(self._q), self.dropped, self.offered
        f = self._file
        return {"file": str(f.path) if f is not None else "", "written": str(self.written), "offered": str(offered),
                "dropped": str(dropped), "queued": str(queued), "snapshots": str(len(self.snapshots)),
                "ring_s": str(self._ring_s), "error": self.error or ""}  # fmt: skip
