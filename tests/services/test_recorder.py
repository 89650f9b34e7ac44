"""The recorder process: records the bus as it travelled, answers snapshot requests (also through the API),
survives a kill -9 with a readable file, is optional (compose profile ``record``) and may not publish."""

from __future__ import annotations

import signal

import httpx
import pytest

from services import compose
from services.launcher import free_port
from services.registry import DEFAULT_SERVICES, SERVICES
from shared.bus.mcap_io import is_complete, load_recording
from shared.bus.messages import SimEvent, SnapshotReply, SnapshotRequest, decode, encode
from tests.factories import wait_subscribed, wait_until


def test_the_recorder_is_optional_and_reads_only():
    assert "recorder" in {s.name for s in SERVICES} and "recorder" not in {s.name for s in DEFAULT_SERVICES}
    services = compose.compose_dict()["services"]
    assert services["recorder"]["profiles"] == ["record"]
    assert all("profiles" not in v for k, v in services.items() if k != "recorder")
    acl = compose.acl_section()
    rules = {r["id"]: r for r in acl["rules"]}
    assert rules["put-recorder"]["key_exprs"] == ["humanav/*/heartbeat/recorder", "humanav/*/status/recorder"]
    assert rules["serve-recorder"]["key_exprs"] == ["humanav/*/record/snapshot"]
    assert "humanav/*/pose/initial" in rules["put-api"]["key_exprs"]


def _events(h, n: int, tag: str) -> None:
    """A burst of ``n`` events (the harness publishes with BLOCK: none is shed before it leaves this process)."""
    for i in range(n):
        h.publish(h.keys.sim_event, SimEvent(kind="start", detail=f"{tag}{i}"))


@pytest.mark.integration
def test_records_the_bus_and_writes_snapshots_on_request(harness, tmp_path):
    rec_dir = tmp_path / "rec"
    port = free_port()
    env = {"HUMANAV_RECORD__DIR": str(rec_dir), "HUMANAV_API__PORT": str(port), "HUMANAV_API__TOKEN": "t"}
    harness.start("recorder", env=env)
    wait_subscribed(harness, harness.keys.sim_event)
    _events(harness, 200, "e")
    harness.status("recorder", pred=lambda s: s.counters.get("recorded", 0) >= 200, timeout=10)
    # on request, straight through the bus …
    (raw,) = harness.query(harness.keys.record_snapshot, encode(SnapshotRequest(reason="test", note="by query")))
    reply = decode(raw, SnapshotReply)
    assert reply.error is None and reply.messages >= 200 and reply.path.endswith("-test.mcap")
    # … and through the API
    harness.start("api", env=env, timeout=90)
    r = httpx.post(f"http://127.0.0.1:{port}/robots/walker1/snapshot", json={"reason": "api"},
                   headers={"Authorization": "Bearer t"}, timeout=30)  # fmt: skip
    assert r.status_code == 201, r.text
    api_snap = r.json()["path"]
    assert harness.stack.stop("recorder") == 0  # SIGTERM: the file is finished (summary, footer)
    assert wait_until(lambda: is_complete(reply.path) and is_complete(api_snap), timeout=10)
    (f,) = list(rec_dir.glob("walker1-*.mcap"))
    info, msgs = load_recording(f)
    assert info.complete and info.metadata["humanav"]["keys"] == "humanav/walker1/**"
    assert len(info.metadata["humanav"]["git_revision"]) in (40, 7) or info.metadata["humanav"]["git_revision"] == "unknown"
    assert '"token": "***"' in info.metadata["settings"]["api"]
    events = [decode(m.data, SimEvent).detail for m in msgs if m.key == harness.keys.sim_event]
    assert events == [f"e{i}" for i in range(200)]  # every one, in order, bytes as they travelled
    snap_events = [m for m in load_recording(reply.path)[1] if m.key == harness.keys.sim_event]
    assert len(snap_events) == 200


@pytest.mark.integration
def test_a_kill_9_leaves_a_readable_file_up_to_its_last_chunk(harness, tmp_path):
    rec_dir = tmp_path / "rec"
    env = {"HUMANAV_RECORD__DIR": str(rec_dir), "HUMANAV_RECORD__CHUNK_S": "0.2"}
    harness.start("recorder", env=env)
    wait_subscribed(harness, harness.keys.sim_event)
    _events(harness, 500, "k")

    def readable() -> int:
        files = list(rec_dir.glob("walker1-*.mcap"))
        if not files:
            return 0
        return sum(1 for m in load_recording(files[0])[1] if m.key == harness.keys.sim_event)

    assert wait_until(lambda: readable() == 500, timeout=15)  # a chunk closed (record.chunk_s) holds them all
    harness.stack.signal("recorder", signal.SIGKILL)
    harness.child("recorder").proc.wait(10)
    (f,) = list(rec_dir.glob("walker1-*.mcap"))
    assert not is_complete(f)  # no summary, no footer …
    info, msgs = load_recording(f)
    assert not info.complete
    assert [decode(m.data, SimEvent).detail for m in msgs if m.key == harness.keys.sim_event] == [f"k{i}" for i in range(500)]
    harness.stack.stop("recorder")
    harness.start("recorder", env=env)  # the next start completes the leftover in place
    assert wait_until(lambda: is_complete(f), timeout=15)
    assert len([m for m in load_recording(f)[1] if m.key == harness.keys.sim_event]) == 500


@pytest.mark.integration
def test_humanav_record_in_the_foreground_records_the_chosen_keys(harness, tmp_path):
    import subprocess
    import sys

    from shared.bus.messages import Heartbeat

    out_dir = tmp_path / "fg"
    proc = subprocess.Popen([sys.executable, "-m", "services.cli", "record", "--keys", "sim/event", "--dir", str(out_dir),
                             "--snapshot-s", "0"], env=harness.stack.env_for(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)  # fmt: skip
    try:
        harness.stack.wait_alive(["recorder"], timeout=60)
        wait_subscribed(harness, harness.keys.sim_event)
        _events(harness, 20, "f")
        harness.publish(harness.keys.heartbeat("other"), Heartbeat(service="other", pid=1, seq=1))
        assert wait_until(lambda: bool(list(out_dir.glob("*.mcap"))) and
                          len(load_recording(next(out_dir.glob("*.mcap")))[1]) >= 20, timeout=15)  # fmt: skip
    finally:
        proc.terminate()
        assert proc.wait(20) == 0
    (f,) = list(out_dir.glob("walker1-*.mcap"))
    info, msgs = load_recording(f)
    assert info.complete and {m.key for m in msgs} == {harness.keys.sim_event}  # only what was asked
    assert info.metadata["humanav"]["keys"] == "humanav/walker1/sim/event"
