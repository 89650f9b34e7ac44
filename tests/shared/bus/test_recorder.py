"""The recorder's core without a bus: bounded queue (drops counted, never waits), per-channel sequences,
rolling files and the disk cap, the ring buffer and incident snapshots, leftovers of a killed recorder."""

from __future__ import annotations

import time

import pytest

from shared.bus import messages as M
from shared.bus.keys import Keys
from shared.bus.mcap_io import RecordingWriter, is_complete, load_recording
from shared.bus.recorder import SNAPSHOT_DIR, RecorderCore, publish_stamp_ns
from shared.bus.session import Counters
from shared.settings import RecordSettings
from tests.factories import wait_until

K = Keys("walker1")


def cfg(**kw) -> RecordSettings:
    return RecordSettings(**{"chunk_s": 0.05, "snapshot_min_interval_s": 0.0, **kw})


def odo(i: int) -> bytes:
    return M.encode(M.Odometry(seq=i, dt_s=0.01, d_left_m=0.0, d_right_m=0.0, stamp_s=1000.0 + i))


def diag(mode: str, seq: int = 0) -> bytes:
    return M.encode(M.ControllerDiagnostics(seq=seq, mode=mode))


def test_publish_stamp_is_read_from_the_head_of_the_map():
    assert publish_stamp_ns(odo(5), -1) == int(1005.0 * 1e9)
    assert publish_stamp_ns(b"\xc1junk", 7) == 7
    assert publish_stamp_ns(M.encode(M.Heartbeat(service="x", pid=1, seq=1, stamp_s=2.5)), 0) == 2_500_000_000


def test_a_full_queue_drops_and_counts_without_waiting(tmp_path):
    counters = Counters()
    core = RecorderCore(cfg(queue_max=100), tmp_path, "walker1", counters=counters)  # not started: nothing drains
    results = [core.offer(K.odometry, odo(i)) for i in range(250)]  # returns at once: nothing drains the queue
    assert results.count(True) == 100 and results.count(False) == 150
    assert core.dropped == 150 == counters.get("dropped") and core.offered == 250


def test_samples_are_written_with_per_channel_sequences_and_times(tmp_path):
    counters = Counters()
    core = RecorderCore(cfg(), tmp_path, "walker1", counters=counters, metadata={"humanav": {"git_revision": "r"}}).start()
    for i in range(30):
        core.offer(K.odometry, odo(i), log_ns=2_000_000_000_000 + i)
        core.offer(K.controller_diag, diag("idle", i), log_ns=2_000_000_000_000 + i)
    assert wait_until(lambda: core.written == 60, timeout=10)
    core.stop()
    (f,) = core.files
    info, msgs = load_recording(f)
    assert info.complete and info.metadata["humanav"]["git_revision"] == "r" and "closed" in info.metadata
    o = [m for m in msgs if m.key == K.odometry]
    assert [m.sequence for m in o] == list(range(1, 31))
    assert o[3].log_ns == 2_000_000_000_003 and o[3].publish_ns == int(1003.0 * 1e9) and o[3].data == odo(3)
    assert counters.get("recorded") == 60 and counters.get("files") == 1


def test_files_roll_over_and_the_oldest_go_beyond_the_cap(tmp_path):
    core = RecorderCore(cfg(split_bytes=100_000, max_total_bytes=1_000_000, compression="none", chunk_bytes=20_000),
                        tmp_path, "walker1").start()  # fmt: skip
    big = b"\x81\xa1x" + b"\xc5" + (60_000).to_bytes(2, "big") + bytes(60_000)  # a 60 kB msgpack map
    t = time.time_ns()
    for i in range(60):
        core.offer(K.sim_event, big, log_ns=t + i * 1_000_000)
        wait_until(lambda i=i: core.written >= i + 1, timeout=10)
    core.stop()
    on_disk = sorted(tmp_path.glob("walker1-*.mcap"))
    assert len(core.files) > 10 and len(on_disk) < len(core.files)  # rolled, and the oldest deleted
    assert sum(p.stat().st_size for p in on_disk) <= 1_000_000 + 200_000  # the cap (+ the file being written)
    assert all(is_complete(p) for p in on_disk)


def test_incidents_write_the_ring_buffer_to_a_snapshot(tmp_path):
    counters = Counters()
    core = RecorderCore(cfg(continuous=False, snapshot_s=1.0), tmp_path, "walker1", counters=counters).start()
    t = time.time_ns()
    for i in range(300):  # 3 s of odometry at 100 Hz; the ring keeps the last second
        core.offer(K.odometry, odo(i), log_ns=t + i * 10_000_000)
    core.offer(K.controller_diag, diag("idle"), log_ns=t + 3_000_000_000)
    core.offer(K.controller_diag, diag("disengaged"), log_ns=t + 3_000_000_001)  # idle → disengaged: no incident
    core.offer(K.controller_diag, diag("guiding"), log_ns=t + 3_010_000_000)
    core.offer(K.controller_diag, diag("disengaged"), log_ns=t + 3_020_000_000)  # guiding → disengaged: one
    core.offer(K.motor_state, M.encode(M.MotorState(seq=1, state="ok", driver="sim", applied_left_nm=0, applied_right_nm=0)))
    core.offer(K.motor_state, M.encode(M.MotorState(seq=2, state="stale", driver="sim", applied_left_nm=0, applied_right_nm=0)))
    assert wait_until(lambda: len(list((tmp_path / SNAPSHOT_DIR).glob("*.mcap"))) == 2, timeout=10)
    info = core.snapshot("api", "asked")
    core.stop()
    assert core.files == [] and list(tmp_path.glob("*.mcap")) == []  # snapshots only
    snaps = {p.name.rsplit("-", 1)[1]: p for p in (tmp_path / SNAPSHOT_DIR).glob("*.mcap")}
    assert set(snaps) == {"disengaged.mcap", "stale.mcap", "api.mcap"} and info.path == snaps["api.mcap"]
    meta, msgs = load_recording(snaps["disengaged.mcap"])
    assert meta.metadata["snapshot"]["reason"] == "disengaged" and "guiding → disengaged" in meta.metadata["snapshot"]["note"]
    span = (msgs[-1].log_ns - msgs[0].log_ns) / 1e9
    assert 0.9 <= span <= 1.0 and msgs[-1].key == K.controller_diag  # the last second before the incident
    assert counters.get("snapshots.disengaged") == 1 and counters.get("snapshots.stale") == 1


def test_snapshots_can_be_off(tmp_path):
    core = RecorderCore(cfg(snapshot_s=0), tmp_path, "walker1").start()
    with pytest.raises(ValueError, match="snapshot_s = 0"):
        core.snapshot()
    core.stop()
    core = RecorderCore(cfg(snapshot_on=["disengaged"]), tmp_path, "walker1").start()
    with pytest.raises(ValueError, match="api"):
        core.snapshot()
    core.stop()


def test_a_killed_recorders_file_is_completed_at_the_next_start(tmp_path):
    w = RecordingWriter(tmp_path / "walker1-20260101T000000000Z.mcap", chunk_bytes=2_000)
    for i in range(500):
        w.write(K.odometry, odo(i), 10**18 + i, 10**18, i + 1)
    w.flush()  # chunks on disk, no summary, no footer: what a kill -9 leaves
    assert not is_complete(w.path)
    core = RecorderCore(cfg(), tmp_path, "walker1").start()
    core.stop()
    assert is_complete(w.path)
    info, msgs = load_recording(w.path)
    assert info.complete and len(msgs) == 500 and "recovered" in info.metadata
