"""Data safety: kill -9 of the API and of behavioural-map builds at random moments leaves the store
consistent with every earlier map and artefact intact (a few trials here; 20+ in
``humanav bench datasafety --trials 20 --json``)."""

from __future__ import annotations

import pytest

from services.reliability.datasafety import StoreSnapshot, geojson_variant, verify_store


def _store_with_map(tmp_path):
    from services.api.store import Store
    from shared import maps as map_io

    s = Store(tmp_path / "data")
    s.put_map("m1", map_io.read_geojson(geojson_variant(1, vertices=50)), source_format="geojson")
    art = s.root / "bmaps" / "bmap-1"
    art.mkdir(parents=True)
    (art / "bmap.npz").write_bytes(b"artefact bytes")
    s.add_artefact("m1", "bmap-1", "bmaps/bmap-1/bmap.npz", map_hash="h")
    s.close()
    return tmp_path / "data"


def test_verify_store_accepts_an_untouched_store(tmp_path) -> None:
    d = _store_with_map(tmp_path)
    assert verify_store(d, StoreSnapshot.take(d)) == []


def test_verify_store_reports_a_changed_artefact_and_a_lost_map(tmp_path) -> None:
    from services.api.store import Store

    d = _store_with_map(tmp_path)
    before = StoreSnapshot.take(d)
    (d / "bmaps" / "bmap-1" / "bmap.npz").write_bytes(b"torn write")
    problems = verify_store(d, before)
    assert any("artefact bmap-1 changed" in p for p in problems)
    s = Store(d)
    s.delete_map("m1")
    s.close()
    problems = verify_store(d, before)
    assert any("earlier map m1 lost" in p for p in problems)
    assert verify_store(d, before, mutable_maps={"m1"}) == []  # the map a request was allowed to delete


@pytest.mark.integration
@pytest.mark.slow
def test_kill9_of_the_api_during_mutating_requests(tmp_path) -> None:
    from services.reliability.datasafety import api_kill_trials

    res = api_kill_trials(4, seed=3, tmp=tmp_path)
    assert res["trials"] == 4
    assert res["inconsistent"] == 0, res["problems"]
    assert res["api_restart_failures"] == 0


@pytest.mark.integration
@pytest.mark.slow
def test_kill9_of_behavioural_map_builds(tmp_path) -> None:
    from services.reliability.datasafety import build_kill_trials

    res = build_kill_trials(2, seed=3, tmp=tmp_path)
    assert res["trials"] == 2
    assert res["inconsistent"] == 0, res["problems"]
    assert res["api_died"] == 0
    assert res["build_after_trials"] == "done"
