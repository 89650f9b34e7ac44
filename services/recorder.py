"""recorder: every sample of ``humanav/<robot>/**`` (or ``record.keys``) to rolling MCAP files, and
incident snapshots (``humanav run recorder``, ``humanav record``, ``humanav up --record``, compose profile
``record``).

A thin shell around :class:`shared.bus.recorder.RecorderCore`: raw subscribers (the payload bytes are
recorded as they travelled, never decoded to be recorded) hand each sample to the core, which never
blocks them; the queryable ``record/snapshot`` (SnapshotRequest → SnapshotReply) writes the ring buffer on
request (``POST /robots/{id}/snapshot``). Files go to ``record.dir`` (default ``<api.data_dir>/recordings``)
with the run's settings (secrets redacted) and git revision as MCAP metadata. The recorder publishes
nothing but its heartbeat and status; counters: ``recorded``, ``dropped``, ``files``, ``snapshots.<why>``.
"""

from __future__ import annotations

import os
import socket
import time
from pathlib import Path

import zenoh

from services.base import Service
from shared.bus.messages import DecodeError, SnapshotReply, SnapshotRequest, decode, encode


def recordings_dir(settings) -> Path:  # type: ignore[no-untyped-def]
    """``record.dir``, or ``<api.data_dir>/recordings``."""
    return Path(settings.record.dir) if settings.record.dir else Path(settings.api.data_dir) / "recordings"


def lower_priority(nice: int, log) -> None:  # type: ignore[no-untyped-def]
    """The control loop first: every thread of this process (zenoh's, already running, included; on Linux a
    nice value is per thread) and those it starts later get ``nice`` added to their nice value."""
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        tids = [0]
    for tid in tids:
        try:
            os.setpriority(os.PRIO_PROCESS, tid, min(19, os.getpriority(os.PRIO_PROCESS, tid) + nice))
        except OSError as exc:
            log.warning("cannot lower the priority of thread %d: %s", tid, exc)


class Recorder(Service):
    name = "recorder"
    tick_hz = 2.0

    def setup(self) -> None:
        from shared.bus.mcap_io import settings_metadata
        from shared.bus.recorder import RecorderCore
        from shared.common.revision import git_revision
        from shared.settings import REPO_ROOT

        cfg = self.settings.record
        if cfg.nice:
            lower_priority(cfg.nice, self.log)
        out = recordings_dir(self.settings)
        prefix = f"humanav/{self.keys.robot_id}/"
        exprs = [prefix + k.strip().lstrip("/") for k in cfg.keys if k.strip()]
        try:
            from importlib.metadata import version

            ver = version("humanav")
        except Exception:  # noqa: BLE001
            ver = "dev"
        meta = {
            "humanav": {"robot_id": self.keys.robot_id, "keys": ",".join(exprs), "git_revision": git_revision(REPO_ROOT),
                        "version": ver, "host": socket.gethostname(), "pid": str(os.getpid()),
                        "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())},
            "settings": settings_metadata(self.settings),
        }  # fmt: skip
        from shared.bus.catalog import json_schema
        from shared.bus.messages import ALL_MESSAGES

        for model in ALL_MESSAGES:  # the channels' schemas now, not while the first samples arrive
            json_schema(model)
        self.core = RecorderCore(cfg, out, self.keys.robot_id, metadata=meta, counters=self.counters).start()
        offer = self.core.offer
        clock = time.time_ns

        counters = self.counters

        def on_sample(sample: zenoh.Sample) -> None:  # the cheapest possible callback: bytes and a time
            try:
                offer(str(sample.key_expr), sample.payload.to_bytes(), clock())
            except Exception:  # noqa: BLE001 - never raise on zenoh's thread
                counters.inc("errors.sample")

        for e in exprs:
            self.bus.subscribe_raw(e, on_sample)
        self.bus.queryable(self.keys.record_snapshot, self.on_snapshot_query)
        self.log.info("recording %s to %s (continuous %s, snapshots of %g s on %s)", ", ".join(exprs), out,
                      cfg.continuous, cfg.snapshot_s, ",".join(cfg.snapshot_on))  # fmt: skip

    def on_snapshot_query(self, query: zenoh.Query) -> None:
        rid = self.keys.robot_id
        try:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            req = decode(payload, SnapshotRequest) if payload else SnapshotRequest(robot_id=rid)
            if req.robot_id != rid:
                raise DecodeError("SnapshotRequest", f"robot_id {req.robot_id!r} is not {rid!r}")
            info = self.core.snapshot(req.reason, req.note, timeout=self.settings.api.snapshot_timeout_s * 0.8)
            reply = SnapshotReply(robot_id=rid, path=str(info.path.resolve()), messages=info.messages,
                                  start_s=info.start_ns / 1e9, end_s=info.end_ns / 1e9)  # fmt: skip
            self.counters.inc("received.record/snapshot")
        except DecodeError as exc:
            self.counters.inc("rejected.record/snapshot")
            reply = SnapshotReply(robot_id=rid, error=exc.reason[:500])
        except (ValueError, TimeoutError) as exc:
            reply = SnapshotReply(robot_id=rid, error=str(exc)[:500])
        query.reply(self.keys.record_snapshot, encode(reply))

    def tick(self, now: float) -> None:
        if self.core.error:
            self.state = "writer-failed"

    def info(self) -> dict[str, str]:
        return self.core.info()

    def teardown(self) -> None:
        self.core.stop()
