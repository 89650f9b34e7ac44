"""Building behavioural maps (shared/bmap/build.py): given paths, coverage rounds, population clearances,
the real model."""

from __future__ import annotations

import math

import pytest

from shared.bmap.artefact import model_identity
from shared.bmap.build import build_behavioural_map
from shared.bmap.circular import angle_diff
from shared.maps.model import FloorMap
from tests.factories import FakeModel, small_corridor_bmap, sq


def test_build_from_given_paths_has_both_directions_per_corridor_cell() -> None:
    bm, fmap = small_corridor_bmap()
    assert bm.coverage["paths"] == 6 and bm.coverage["windows"] > 0
    modes = bm.modes_at(4.5, 0.5)
    assert {m.cls for m in modes} == {"straight"}
    dirs = sorted(m.theta for m in modes)
    assert len(dirs) == 2
    assert angle_diff(dirs[0], math.pi) < 0.05 or angle_diff(dirs[1], math.pi) < 0.05
    assert any(angle_diff(d, 0.0) < 0.05 for d in dirs)
    assert sum(m.prior for m in modes) == pytest.approx(1.0)
    assert bm.modes_at(-3.0, 1.0) == [] and bm.modes_at(4.5, 50.0) == []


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


def test_the_block_has_no_import_cycle() -> None:
    from tests.factories import module_imports, package_import_cycle

    assert package_import_cycle("shared.bmap") is None
    for m in ("circular", "records", "modes", "artefact", "coverage"):
        assert "shared.bmap.build" not in module_imports(f"shared.bmap.{m}")  # the build sits on top
    deps = {i for i in module_imports("shared.bmap.circular") if i.startswith("shared.")}
    assert {i for i in deps if not i.startswith("shared.common")} == set()
