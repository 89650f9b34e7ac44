"""The SQLite registry + data dir: atomic writes, recovery, consistency check, missions."""

from __future__ import annotations

import dataclasses

import pytest

from services.api.store import Conflict, NotFound, Store, StoreError, atomic_write
from shared.maps.loading import load_map


@pytest.fixture
def store(tmp_path):
    s = Store(tmp_path / "data")
    yield s
    s.close()


def test_put_load_replace_delete(store):
    fmap = load_map("cross")
    rec = store.put_map("cross", fmap, source_format="bundled")
    assert rec.version == 1 and store.load_map("cross").content_hash() == fmap.content_hash()
    with pytest.raises(Conflict):
        store.put_map("cross", fmap, source_format="bundled")
    moved = dataclasses.replace(fmap, places=fmap.places[:1])
    rec2 = store.put_map("cross", moved, source_format="bundled", replace=True)
    assert rec2.version == 2 and rec2.file != rec.file
    assert not (store.root / rec.file).exists(), "the old version's file is removed"
    assert store.check() == []
    store.delete_map("cross")
    with pytest.raises(NotFound):
        store.get_map("cross")
    with pytest.raises(StoreError):
        store.put_map("bad id", fmap, source_format="x")


def test_reopen_keeps_everything(tmp_path):
    s = Store(tmp_path / "d")
    s.put_map("cross", load_map("cross"), source_format="bundled")
    s.add_mission("m1", "walker1", "cross", "", (1.0, 10.0), "west", {"type": "FeatureCollection", "features": []})
    s.close()
    s = Store(tmp_path / "d")
    assert [m.id for m in s.list_maps()] == ["cross"]
    assert s.current_mission("walker1").id == "m1"
    s.close()


def test_recover_removes_partial_files_and_fails_stale_jobs(store):
    store.put_map("cross", load_map("cross"), source_format="bundled")
    (store.tmp_dir / ".x.geojson.123.tmp").write_bytes(b'{"type": "Feat')  # a write interrupted by kill -9
    orphan = store.root / "maps" / "cross" / "deadbeef.geojson"  # renamed but never registered
    orphan.write_bytes(b"{}")
    job = store.create_job("cross", "bmap", {})
    store.update_job(job.id, state="running", pid=2**22 + 12345)  # no such process
    done = store.recover()
    assert done == {"tmp_files": 1, "orphan_files": 1, "stale_jobs": 1}
    assert store.get_job(job.id).state == "failed" and "interrupted" in store.get_job(job.id).error
    assert store.check() == []


def test_check_detects_a_corrupted_map_file(store):
    rec = store.put_map("cross", load_map("cross"), source_format="bundled")
    (store.root / rec.file).write_bytes(b'{"type": "FeatureCollection", "features": [')
    problems = store.check()
    assert problems and "does not parse" in problems[0]


def test_missions_supersede_and_block_delete(store):
    store.put_map("cross", load_map("cross"), source_format="bundled")
    store.add_mission("m1", "walker1", "cross", "", (1.0, 10.0), None, {})
    store.add_mission("m2", "walker1", "cross", "", (19.0, 10.0), None, {})
    assert store.get_mission("m1").state == "superseded"
    assert store.current_mission("walker1").id == "m2"
    with pytest.raises(Conflict, match="walker1"):
        store.delete_map("cross")
    store.end_mission("m2")
    assert store.current_mission("walker1") is None
    store.delete_map("cross")


def test_atomic_write_replaces_whole_file(tmp_path):
    p = tmp_path / "f.bin"
    atomic_write(p, b"old")
    atomic_write(p, b"new content")
    assert p.read_bytes() == b"new content"
    assert [x.name for x in tmp_path.iterdir()] == ["f.bin"]


def test_artefact_registration_activates_and_finishes_job(store):
    store.put_map("cross", load_map("cross"), source_format="bundled")
    job = store.create_job("cross", "bmap", {"seed": 1})
    d = store.artefact_dir("bmap-1")
    d.mkdir(parents=True)
    (d / "a.npz").write_bytes(b"x")
    store.add_artefact("cross", "bmap-1", "bmaps/bmap-1/a.npz", map_hash="h", job_id=job.id)
    assert store.get_map("cross").active_bmap_id == "bmap-1"
    assert store.get_job(job.id).state == "done" and store.get_job(job.id).artefact_id == "bmap-1"
    assert store.check() == []
    with pytest.raises(StoreError):
        store.add_artefact("cross", "bmap-2", "bmaps/bmap-2/missing.npz", map_hash="h")
