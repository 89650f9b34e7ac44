"""Dataset builder: path-level split, balance, rotation augmentation, reproducible artefact."""

from __future__ import annotations

import numpy as np
import pytest

from shared.behaviour.dataset import (
    TEST,
    TRAIN,
    VAL,
    DatasetConfig,
    DatasetError,
    WindowDataset,
    arc_path,
    build_dataset,
    clothoid_path,
    rotate_path,
    split_paths,
    synthetic_turn_paths,
    turn_path,
)
from shared.behaviour.labels import AMBIGUOUS
from shared.planning.sampling import PathSet


def test_clothoid_path_geometry() -> None:
    p = arc_path(2 * np.pi * 2.0, 0.5)  # full circle of radius 2
    np.testing.assert_allclose(p.x, 2.0 * np.sin(p.s / 2.0), atol=1e-4)
    np.testing.assert_allclose(np.hypot(p.x, p.y - 2.0), 2.0, atol=1e-4)
    np.testing.assert_allclose(np.diff(p.s), 0.1, atol=1e-9)
    q = turn_path(np.pi / 2, 2.0)
    assert abs(q.theta[-1] - np.pi / 2) < 1e-9
    np.testing.assert_allclose(np.hypot(np.diff(q.x), np.diff(q.y)), 0.1, atol=1e-4)


def test_rotation_preserves_window_shape_and_curvature() -> None:
    p = clothoid_path([(2.0, 0.0, 0.4), (2.0, 0.4, 0.4)])
    r = rotate_path(p, 1.2)
    np.testing.assert_allclose(r.kappa, p.kappa)
    np.testing.assert_allclose(np.hypot(np.diff(r.x), np.diff(r.y)), np.hypot(np.diff(p.x), np.diff(p.y)), atol=1e-12)
    np.testing.assert_allclose(r.theta - p.theta, 1.2)


def test_split_is_path_level_and_stratified() -> None:
    labels = np.repeat([0, 1, 2], 100)
    sp = split_paths(labels, (0.7, 0.15, 0.15), seed=4)
    for c in range(3):
        assert np.sum((labels == c) & (sp == TRAIN)) == 70
        assert np.sum((labels == c) & (sp == TEST)) == 15
    np.testing.assert_array_equal(sp, split_paths(labels, (0.7, 0.15, 0.15), seed=4))


@pytest.mark.parametrize("rotation", ["none", "random"])
def test_no_path_in_two_splits(rotation: str) -> None:
    ps = synthetic_turn_paths(60, seed=1)
    ds = build_dataset(ps, DatasetConfig(rotation=rotation, rotation_copies=2), map_hash="m")
    train_paths = set(ds.path_index[ds.split == TRAIN].tolist())
    val_paths = set(ds.path_index[ds.split == VAL].tolist())
    test_paths = set(ds.path_index[ds.split == TEST].tolist())
    assert train_paths and val_paths and test_paths
    assert not (train_paths & test_paths) and not (train_paths & val_paths) and not (val_paths & test_paths)
    np.testing.assert_array_equal(ds.split, ds.path_split[ds.path_index])
    assert ds.windows.shape[1:] == (5, 12) and ds.windows.dtype == np.float32


def test_rotation_augmentation_gives_all_headings() -> None:
    ps = PathSet([arc_path(3.0, 0.0)] * 30, np.full(30, 2))
    ds = build_dataset(ps, DatasetConfig(rotation="random", rotation_copies=3), map_hash="m")
    heading = np.arctan2(ds.windows[:, 3, 0], ds.windows[:, 2, 0])
    hist, _ = np.histogram(heading, bins=8, range=(-np.pi, np.pi))
    assert np.all(hist > 0)
    ds0 = build_dataset(ps, DatasetConfig(rotation="none"), map_hash="m")
    np.testing.assert_allclose(ds0.windows[:, 2], 1.0)


def test_balanced_indices_and_ambiguous_excluded() -> None:
    ps = synthetic_turn_paths(45, seed=2)
    ds = build_dataset(ps, DatasetConfig(), map_hash="m")
    idx = ds.indices(TRAIN, labelled=True, balanced=True, seed=0)
    counts = np.bincount(ds.labels[idx], minlength=3)
    assert counts[0] == counts[1] == counts[2] > 0
    assert np.all(ds.labels[ds.indices(TRAIN)] != AMBIGUOUS)
    assert np.all(ds.split[idx] == TRAIN)


def test_artefact_roundtrip_and_reproducible(tmp_path) -> None:
    ps = synthetic_turn_paths(24, seed=5)
    cfg = DatasetConfig(rotation="random", label_protocol="paper")
    a = build_dataset(ps, cfg, map_hash="abc")
    b = build_dataset(ps, cfg, map_hash="abc")
    assert a.dataset_hash == b.dataset_hash
    assert build_dataset(ps, DatasetConfig(rotation="random", rotation_seed=1), map_hash="abc").dataset_hash != a.dataset_hash
    f = tmp_path / "d.npz"
    a.save(f)
    c = WindowDataset.load(f)
    assert c.dataset_hash == a.dataset_hash and c.config == cfg and c.meta["map_hash"] == "abc"
    np.testing.assert_array_equal(c.windows, a.windows)
    with pytest.raises(DatasetError):
        WindowDataset.load(tmp_path / "missing.npz")


def test_paper_protocol_needs_labelled_paths() -> None:
    ps = PathSet([arc_path(3.0, 0.3)], np.array([-1]))
    with pytest.raises(DatasetError):
        build_dataset(ps, DatasetConfig(label_protocol="paper"))
    with pytest.raises(DatasetError):
        DatasetConfig(split=(0.5, 0.5, 0.5))
