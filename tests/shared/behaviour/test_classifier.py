"""Inference API, numpy fast path, artefacts, the shipped model, a tiny training run."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from shared.behaviour.classifier import (
    Classifier,
    ClassifierError,
    accuracy_report,
    derive_seed,
    evaluate,
    load_model,
    resolve_model_dir,
    save_model,
)
from shared.behaviour.dataset import TEST, DatasetConfig, arc_path, build_dataset, straight_path, synthetic_turn_paths
from shared.behaviour.labels import LEFT, RIGHT, STRAIGHT
from shared.behaviour.nets import BehaviourNet, NetConfig
from shared.behaviour.training import TrainConfig, train
from shared.behaviour.windows import CLASSES, FEATURES, sliding_windows


def _w(p):
    return sliding_windows(p.x, p.y, p.theta, p.kappa)


@pytest.fixture(scope="module")
def shipped() -> Classifier:
    return load_model("default")


def test_shipped_model_metadata(shipped: Classifier) -> None:
    m = shipped.meta
    assert m["features"] == list(FEATURES) and m["classes"] == list(CLASSES)
    assert m["n"] == 12 and m["ds_m"] == 0.1 and m["label_protocol"] in ("geometric", "paper")
    for key in ("training_set_hash", "map_hash", "train_seeds", "metrics", "versions", "normalisation"):
        assert key in m
    assert (resolve_model_dir("default") / "weights.pt").stat().st_size < 200_000


@pytest.mark.parametrize("theta0", [0.0, np.pi / 2, 2.3, -1.0])
def test_shipped_model_classifies_arcs(shipped: Classifier, theta0: float) -> None:
    for p, want in (
        (arc_path(3.0, 0.5, theta0=theta0), LEFT),
        (arc_path(3.0, -0.5, theta0=theta0), RIGHT),
        (straight_path(3.0, theta0=theta0), STRAIGHT),
    ):
        probs, lat = shipped.classify(_w(p))
        assert probs.shape == (len(p) - 11, 3) and lat.shape == (len(p) - 11, 5)
        assert np.all(probs.argmax(1) == want), (theta0, want, probs.mean(0))
        single, z = shipped.classify(_w(p)[0])
        assert single.shape == (1, 3) and z.shape == (1, 5)


def test_numpy_fast_path_equals_torch(shipped: Classifier) -> None:
    w = np.concatenate([_w(p) for p in synthetic_turn_paths(9, seed=7).paths])[::7]
    from shared.behaviour.calibration import apply_temperature

    with torch.inference_mode():
        p_t, z_t = shipped.net(torch.from_numpy(w))
    want = apply_temperature(p_t.numpy(), shipped.temperature)  # the shipped model's calibration
    for i in range(len(w)):
        p, z = shipped.classify_one(w[i])
        np.testing.assert_allclose(p, want[i], atol=1e-5)
        np.testing.assert_allclose(z, z_t[i].numpy(), atol=1e-4)
    probs, lat = shipped.classify(w)
    np.testing.assert_allclose(probs, want, atol=1e-5)


def test_fast_path_without_shortcut_and_other_activation() -> None:
    torch.manual_seed(1)
    net = BehaviourNet(NetConfig(linear_shortcut=False, activation="tanh"))
    net.set_normalisation(torch.tensor([0.1, -0.2, 0.0, 0.1, 0.05]), torch.tensor([0.4, 0.5, 0.7, 0.7, 0.3]))
    clf = Classifier(net, {})
    w = _w(arc_path(2.0, 0.3))
    with torch.inference_mode():
        p_t, z_t = net(torch.from_numpy(w))
    for i in range(len(w)):
        p, z = clf.classify_one(w[i])
        np.testing.assert_allclose(p, p_t[i].numpy(), atol=1e-5)
        np.testing.assert_allclose(z, z_t[i].numpy(), atol=1e-5)


def test_shape_errors(shipped: Classifier) -> None:
    with pytest.raises(ClassifierError):
        shipped.classify(np.zeros((3, 5, 11), np.float32))
    with pytest.raises(ClassifierError):
        shipped.classify_one(np.zeros((4, 12), np.float32))
    with pytest.raises(ClassifierError):
        Classifier.set_threads(0)


def test_missing_and_broken_models(tmp_path) -> None:
    with pytest.raises(ClassifierError, match="no model"):
        load_model("definitely-not-a-model")
    (tmp_path / "metadata.json").write_text("{not json")
    (tmp_path / "weights.pt").write_bytes(b"x")
    with pytest.raises(ClassifierError):
        load_model(tmp_path)


def test_save_load_roundtrip(tmp_path) -> None:
    torch.manual_seed(2)
    net = BehaviourNet(NetConfig())
    save_model(tmp_path / "m", net, {"label_protocol": "paper", "ds_m": 0.1, "name": "m"})
    clf = load_model(tmp_path / "m")
    assert clf.label_protocol == "paper"
    assert json.loads((tmp_path / "m" / "metadata.json").read_text())["versions"]["torch"] == torch.__version__
    x = _w(arc_path(2.0, 0.2))
    with torch.inference_mode():
        np.testing.assert_allclose(clf.classify(x)[0], net(torch.from_numpy(x))[0].numpy(), atol=1e-6)


def test_accuracy_report_and_seeds() -> None:
    rep = accuracy_report(np.array([0, 0, 1, 2, -1]), np.array([0, 1, 1, 2, 0]))
    assert rep["confusion"] == [[1, 1, 0], [0, 1, 0], [0, 0, 1]]
    assert rep["accuracy"]["left"] == 0.5 and rep["accuracy"]["average"] == pytest.approx(2.5 / 3)
    assert derive_seed("train", 0) != derive_seed("eval", 0)
    assert derive_seed("eval", 3) == derive_seed("eval", 3) < 2**31


def test_tiny_training_run_learns() -> None:
    ps = synthetic_turn_paths(120, seed=11)
    ds = build_dataset(ps, DatasetConfig(rotation="random"), map_hash="none")
    cfg = TrainConfig(net1_epochs=4, net1_windows_per_epoch=8000, net2_epochs=25, seed=0, threads=1)
    net, rep = train(ds, NetConfig(), cfg)
    clf = Classifier(net, {"label_protocol": "geometric"})
    te = ds.indices(TEST)
    res = evaluate(clf, ds.windows[te], ds.labels[te])
    assert res["accuracy"]["average"] > 0.7, res["accuracy"]
    assert min(res["accuracy"][c] for c in CLASSES) > 0.5
    assert rep["net1_val_loss"] <= rep["net1_pca_val_loss"] * 1.01
    assert set(res["rmse"]) == set(FEATURES)
