"""Behavioural map: circular statistics, window → cell assignment, clustering into modes,
build + coverage (fake and real model), artefact round trip and mismatch errors, plotting."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from shared.bmap.behavioural_map import (
    FORMAT_VERSION,
    BehaviouralMap,
    BehaviouralMapError,
    WindowRecords,
    angle_diff,
    build_behavioural_map,
    circular_mean,
    circular_modes,
    circular_spread,
    cluster_modes,
    default_bmap_path,
    model_identity,
    path_windows_in_cells,
    plot_behavioural_map,
)
from shared.bmap.grid import SquareGrid
from shared.maps.model import FloorMap
from shared.planning.sampling import PathSet, SampledPath
from shared.behaviour.windows import CLASSES
from tests.factories import REPO, FakeModel, sq
from tests.factories import straight_path as straight

CROSS_BMAP = REPO / "models" / "bmaps" / "cross.npz"


def corridor_map() -> FloorMap:
    return FloorMap("corridor", sq(0, 0, 8, 2))


# ---------------------------------------------------------------------- circular statistics
def test_circular_mean_wraps_and_spread() -> None:
    m, r = circular_mean(np.array([math.pi - 0.1, -math.pi + 0.1]))
    assert abs(abs(m) - math.pi) < 1e-9 and r == pytest.approx(math.cos(0.1))
    m, r = circular_mean(np.array([0.0, math.pi / 2]))
    assert m == pytest.approx(math.pi / 4)
    assert circular_spread(1.0) == 0.0
    assert circular_spread(math.exp(-0.5 * 0.2**2)) == pytest.approx(0.2)
    assert angle_diff(3.1, -3.1) == pytest.approx(2 * math.pi - 6.2)


def test_circular_modes_separates_opposite_directions_and_merges_close_ones() -> None:
    rng = np.random.default_rng(0)
    t = np.concatenate([rng.normal(0.0, 0.05, 50), rng.normal(math.pi, 0.05, 30)])
    lab = circular_modes(t, merge_rad=0.6)
    assert len(set(lab.tolist())) == 2
    assert len(set(lab[:50].tolist())) == 1 and len(set(lab[50:].tolist())) == 1
    # two bumps 0.3 rad apart are one mode at merge 0.6, two at merge 0.2
    t2 = np.concatenate([rng.normal(0.0, 0.02, 40), rng.normal(0.3, 0.02, 40)])
    assert len(set(circular_modes(t2, merge_rad=0.6).tolist())) == 1
    assert len(set(circular_modes(t2, merge_rad=0.2).tolist())) == 2
    # one cluster across the ±π seam stays one mode
    t3 = np.concatenate([rng.normal(math.pi - 0.05, 0.02, 20), rng.normal(-math.pi + 0.05, 0.02, 20)])
    assert len(set(circular_modes(t3, merge_rad=0.6).tolist())) == 1


# ---------------------------------------------------------------------- windows → cells
def test_path_windows_in_cells_uses_last_sample_cell_and_in_cell_headings() -> None:
    g = SquareGrid(0.0, 0.0, 1.0, 8, 2, np.ones((2, 8)))
    p = straight(0.05, 0.5, 0.0, 3.0)
    w, cell, theta, kappa = path_windows_in_cells(p, g, 12)
    assert w.shape == (len(p) - 11, 5, 12)
    ends = np.arange(11, len(p))
    assert np.array_equal(cell, g.flat_index(p.x[ends], p.y[ends]))
    assert np.allclose(theta, 0.0) and np.allclose(kappa, 0.0)
    # heading +x until x = 1, then +y: windows ending in the second cell only see its samples
    s = np.arange(0, 2.0, 0.1)
    x = np.where(s < 0.95, 0.05 + s, 0.95 + 0.05)
    y = np.where(s < 0.95, 0.5, 0.5 + (s - 0.95))
    th = np.where(s < 0.95, 0.0, math.pi / 2)
    bent = SampledPath(s, x + 0.5 * (s >= 0.95), y, th, np.zeros_like(s))
    w, cell, theta, _ = path_windows_in_cells(bent, g, 12)
    in_second = cell == int(g.flat(1, 0))
    assert in_second.any()
    assert np.allclose(theta[in_second], math.pi / 2)


def _records(cells: list[int], classes: list[int], thetas: list[float]) -> WindowRecords:
    n = len(cells)
    z = np.column_stack([np.asarray(thetas), np.arange(n), np.zeros(n), np.zeros(n), np.ones(n)]).astype(np.float32)
    return WindowRecords(np.asarray(cells, np.int64), np.asarray(thetas, float), np.full(n, 0.01),
                         np.asarray(classes, np.int64), np.full(n, 0.9, np.float32), z)


def test_cluster_modes_per_cell_and_class() -> None:
    rng = np.random.default_rng(1)
    S, L = CLASSES.index("straight"), CLASSES.index("left")
    th = list(rng.normal(0.0, 0.05, 60)) + list(rng.normal(math.pi, 0.05, 30)) + list(rng.normal(1.2, 0.05, 10))
    cls = [S] * 90 + [L] * 10
    th += [0.5, 0.5]  # two stray windows in cell 3: below min_windows, dropped
    cls += [S, S]
    cells = [0] * 100 + [3, 3]
    rec = _records(cells, cls, th)
    t = cluster_modes(rec, 4, merge_rad=0.6, min_windows=3, min_fraction=0.02)
    assert list(t["mode_cell"]) == [0, 0, 0]
    assert list(t["mode_count"]) == [60, 30, 10]  # sorted by prior
    assert np.allclose(t["mode_prior"], [0.6, 0.3, 0.1])
    assert list(t["mode_class"]) == [S, S, L]
    assert abs(t["mode_theta"][0]) < 0.05 and abs(abs(t["mode_theta"][1]) - math.pi) < 0.05
    assert t["mode_theta"][2] == pytest.approx(1.2, abs=0.05)
    assert np.all(t["mode_spread"] < 0.1)
    # z centroid = mean latent of the members (first latent component is θ here)
    assert t["mode_z"][0, 0] == pytest.approx(float(np.mean(th[:60])), abs=1e-5)
    assert t["mode_z"].shape == (3, 5)


# ---------------------------------------------------------------------- artefact
def _small_bmap(model_id: str = "fake-geometric-v1") -> tuple[BehaviouralMap, FloorMap]:
    fmap = corridor_map()
    paths = [straight(0.3, 0.4, 0.0, 7.4), straight(7.7, 0.8, math.pi, 7.4)] * 3
    bm = build_behavioural_map(fmap, FakeModel(model_id), paths=PathSet(paths, np.full(len(paths), -1)))
    return bm, fmap


def test_build_from_given_paths_has_both_directions_per_corridor_cell() -> None:
    bm, fmap = _small_bmap()
    assert bm.coverage["paths"] == 6 and bm.coverage["windows"] > 0
    modes = bm.modes_at(4.5, 0.5)
    assert {m.cls for m in modes} == {"straight"}
    dirs = sorted(m.theta for m in modes)
    assert len(dirs) == 2
    assert angle_diff(dirs[0], math.pi) < 0.05 or angle_diff(dirs[1], math.pi) < 0.05
    assert any(angle_diff(d, 0.0) < 0.05 for d in dirs)
    assert sum(m.prior for m in modes) == pytest.approx(1.0)
    assert bm.modes_at(-3.0, 1.0) == [] and bm.modes_at(4.5, 50.0) == []


def test_round_trip(tmp_path: Path) -> None:
    bm, fmap = _small_bmap()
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
    bm, fmap = _small_bmap()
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


def test_build_with_coverage_rounds_covers_every_reachable_cell() -> None:
    fmap = FloorMap("room", sq(0, 0, 8, 3))
    bm = build_behavioural_map(fmap, FakeModel(), seed=3, min_samples=20)
    cov = bm.coverage
    assert cov["reachable_cells"] == 24 and cov["valid_cells"] == 24
    assert cov["covered_fraction"] == 1.0 and cov["uncovered"] == []
    assert cov["min_windows_reachable"] >= 20
    assert cov["rounds"][0]["kind"] == "random" and cov["paths"] == sum(r["paths"] for r in cov["rounds"])
    assert bm.meta["model_name"] == "fake" and bm.model_id == "fake-geometric-v1"
    # deterministic for a seed
    again = build_behavioural_map(fmap, FakeModel(), seed=3, min_samples=20)
    assert again.bmap_id == bm.bmap_id


def test_first_round_repeats_on_each_population_clearance_and_skips_one_the_map_cannot_take(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from shared import settings

    fmap = FloorMap("room", sq(0, 0, 8, 3))
    default = build_behavioural_map(fmap, FakeModel(), seed=3, min_samples=20)
    kinds = [r["kind"] for r in default.coverage["rounds"]]
    assert kinds[:2] == ["random", "random@0.6m"]
    assert default.coverage["rounds"][1]["paths"] > 0
    monkeypatch.setenv("HUMANAV_BMAP__POPULATION_CLEARANCES_M", "[]")
    settings.get_settings.cache_clear()
    try:
        one = build_behavioural_map(fmap, FakeModel(), seed=3, min_samples=20)
        assert [r["kind"] for r in one.coverage["rounds"]][1:2] != ["random@0.6m"]
        assert one.coverage["windows"] < default.coverage["windows"]
        # a clearance wider than the room: that population is skipped with its reason
        monkeypatch.setenv("HUMANAV_BMAP__POPULATION_CLEARANCES_M", "[2.0]")
        settings.get_settings.cache_clear()
        wide = build_behavioural_map(fmap, FakeModel(), seed=3, min_samples=20)
        skipped = [r for r in wide.coverage["rounds"] if r["kind"] == "random@2m"]
        assert skipped and skipped[0]["paths"] == 0 and "2.0 m" in skipped[0]["skipped"]
        assert wide.coverage["covered_fraction"] == 1.0
    finally:
        monkeypatch.delenv("HUMANAV_BMAP__POPULATION_CLEARANCES_M")
        settings.get_settings.cache_clear()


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


def test_plot(tmp_path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    bm, fmap = _small_bmap()
    fig, ax = plt.subplots()
    plot_behavioural_map(bm, fmap, ax, route=straight(0.3, 1.0, 0.0, 7.0))
    fig.savefig(tmp_path / "b.png")
    plt.close(fig)
    assert (tmp_path / "b.png").read_bytes()[:4] == b"\x89PNG"


# ---------------------------------------------------------------------- real model, shipped artefact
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


def test_real_model_build_from_a_few_paths() -> None:
    from shared.behaviour.classifier import load_model
    from shared.maps.loading import load_map
    from shared.planning.paths import generate_random_paths

    fmap = load_map("cross")
    model = load_model("default")
    ps = generate_random_paths(fmap, 20, seed=5, workers=1)
    bm = build_behavioural_map(fmap, model, paths=ps)
    assert bm.model_id == model_identity(model)
    assert bm.coverage["paths"] == 20 and bm.n_modes > 0
    assert bm.latent == model.latent
