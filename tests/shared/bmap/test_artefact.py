"""The behavioural-map artefact (shared/bmap/artefact.py): round trip, mismatch errors, model identity,
the shipped cross artefact."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from shared.bmap.artefact import FORMAT_VERSION, BehaviouralMap, BehaviouralMapError, default_bmap_path, model_identity
from shared.bmap.circular import angle_diff
from shared.maps.model import FloorMap
from tests.factories import REPO, FakeModel, small_corridor_bmap, sq

CROSS_BMAP = REPO / "models" / "bmaps" / "cross.npz"


def test_round_trip(tmp_path: Path) -> None:
    bm, fmap = small_corridor_bmap()
    out = bm.save(tmp_path / "b.npz")
    bm2 = BehaviouralMap.load(out, fmap=fmap, model_id="fake-geometric-v1")
    assert bm2.bmap_id == bm.bmap_id and len(bm.bmap_id) == 64
    assert bm2.map_hash == fmap.content_hash() and bm2.model_id == "fake-geometric-v1"
    assert bm2.grid.to_json() == bm.grid.to_json()
    assert bm2.coverage == json.loads(json.dumps(bm.coverage))
    assert bm2.modes_at(4.5, 0.5) == bm.modes_at(4.5, 0.5)
    assert np.array_equal(bm2.class_counts, bm.class_counts)
    assert bm2.summary()["modes"] == bm.n_modes


def test_load_refuses_mismatches_and_bad_files(tmp_path: Path) -> None:
    bm, fmap = small_corridor_bmap()
    out = bm.save(tmp_path / "b.npz")
    other = FloorMap("other", sq(0, 0, 9, 2))
    with pytest.raises(BehaviouralMapError, match="built for map 'corridor'"):
        BehaviouralMap.load(out, fmap=other)
    with pytest.raises(BehaviouralMapError, match="built with model"):
        BehaviouralMap.load(out, model_id="another-model")
    with pytest.raises(BehaviouralMapError, match="does not exist"):
        BehaviouralMap.load(tmp_path / "missing.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(BehaviouralMapError, match="unreadable"):
        BehaviouralMap.load(tmp_path / "junk.npz")
    # another format version
    with np.load(out) as z:
        arrays = {k: z[k] for k in z.files}
    header = json.loads(bytes(arrays["header"]).decode())
    header["version"] = FORMAT_VERSION + 1
    arrays["header"] = np.frombuffer(json.dumps(header).encode(), np.uint8)
    np.savez(tmp_path / "v2.npz", **arrays)
    with pytest.raises(BehaviouralMapError, match="format version"):
        BehaviouralMap.load(tmp_path / "v2.npz")
    # tampered content no longer matches its id
    header["version"] = FORMAT_VERSION
    arrays["header"] = np.frombuffer(json.dumps(header).encode(), np.uint8)
    arrays["mode_theta"] = arrays["mode_theta"] + 0.5
    np.savez(tmp_path / "t.npz", **arrays)
    with pytest.raises(BehaviouralMapError, match="does not match its id"):
        BehaviouralMap.load(tmp_path / "t.npz")


def test_model_identity_prefers_explicit_id_and_hashes_files(tmp_path: Path) -> None:
    assert model_identity(FakeModel("abc")) == "abc"

    class M:
        meta = {"_dir": str(tmp_path)}

    (tmp_path / "weights.pt").write_bytes(b"w1")
    (tmp_path / "metadata.json").write_text("{}")
    a = model_identity(M())
    (tmp_path / "weights.pt").write_bytes(b"w2")
    assert model_identity(M()) != a and len(a) == 64

    class Bare:
        meta: dict = {}

    with pytest.raises(BehaviouralMapError):
        model_identity(Bare())


def test_default_bmap_path() -> None:
    assert default_bmap_path("cross") == REPO / "models" / "bmaps" / "cross.npz"


@pytest.fixture(scope="module")
def cross_bmap() -> BehaviouralMap:
    from shared.behaviour.classifier import load_model
    from shared.maps.loading import load_map

    model = load_model("default")
    return BehaviouralMap.load(CROSS_BMAP, fmap=load_map("cross"), model_id=model_identity(model))


def test_shipped_cross_map_is_covered_and_small(cross_bmap: BehaviouralMap) -> None:
    cov = cross_bmap.coverage
    assert cov["reachable_cells"] == 144 and cov["covered_fraction"] == 1.0
    assert cov["min_windows_reachable"] >= cov["min_samples_per_cell"] == 30
    assert CROSS_BMAP.stat().st_size < 200_000


@pytest.mark.parametrize("x, y, axis", [(3.5, 10.5, 0.0), (15.5, 9.5, 0.0), (10.5, 3.5, math.pi / 2), (9.5, 16.5, math.pi / 2)])
def test_corridor_cells_have_both_directions_of_travel(cross_bmap: BehaviouralMap, x: float, y: float, axis: float) -> None:
    straight_modes = [m for m in cross_bmap.modes_at(x, y) if m.cls == "straight" and m.prior >= 0.1]
    assert any(angle_diff(m.theta, axis) < 0.35 for m in straight_modes), straight_modes
    assert any(angle_diff(m.theta, axis + math.pi) < 0.35 for m in straight_modes), straight_modes
