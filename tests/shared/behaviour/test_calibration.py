"""Calibration of the classifier's confidence: soft targets over the ambiguous band, ECE, temperature scaling."""

from __future__ import annotations

import numpy as np
import pytest

from shared.behaviour.calibration import apply_temperature, expected_calibration_error, fit_temperature, soft_targets


def test_soft_targets_are_one_hot_outside_the_ambiguous_band_and_linear_inside() -> None:
    t = soft_targets(np.array([0.0, 0.2, -0.2, 0.09, -0.075]))
    assert t[0].tolist() == [0.0, 0.0, 1.0] and t[1].tolist() == [1.0, 0.0, 0.0] and t[2].tolist() == [0.0, 1.0, 0.0]
    assert t[3] == pytest.approx([0.5, 0.0, 0.5])
    assert t[4] == pytest.approx([0.0, 0.25, 0.75])
    assert np.allclose(t.sum(1), 1.0)


def test_a_calibrated_forecaster_has_near_zero_ece_and_an_overconfident_one_does_not() -> None:
    rng = np.random.default_rng(0)
    n = 20000
    conf = rng.uniform(0.4, 1.0, n)
    hit = rng.uniform(size=n) < conf  # right with the probability it states
    p = np.zeros((n, 3))
    p[:, 0] = conf
    p[:, 1] = p[:, 2] = (1 - conf) / 2
    t = np.zeros((n, 3))
    t[hit, 0] = 1.0
    t[~hit, 1] = 1.0
    assert expected_calibration_error(p, t)["ece"] < 0.02
    sharp = np.zeros_like(p)
    sharp[:, 0] = 0.99
    sharp[:, 1] = sharp[:, 2] = 0.005
    assert expected_calibration_error(sharp, t)["ece"] > 0.2


def test_temperature_scaling_recovers_a_known_temperature_and_keeps_the_argmax() -> None:
    rng = np.random.default_rng(1)
    logits = rng.normal(0, 3, (5000, 3))
    true_p = np.exp(logits) / np.exp(logits).sum(1, keepdims=True)
    t = np.eye(3)[[rng.choice(3, p=q) for q in true_p]]
    over = apply_temperature(true_p, 0.5)  # twice as sharp as the truth
    T = fit_temperature(over, t)
    assert T == pytest.approx(2.0, rel=0.15)
    assert (apply_temperature(over, T).argmax(1) == over.argmax(1)).all()
    assert expected_calibration_error(apply_temperature(over, T), t)["ece"] < expected_calibration_error(over, t)["ece"]


def test_ece_of_nothing_is_none() -> None:
    assert expected_calibration_error(np.zeros((0, 3)), np.zeros((0, 3)))["ece"] is None


def test_the_shipped_model_applies_its_temperature() -> None:
    from shared.behaviour.classifier import load_model

    clf = load_model("default")
    w = np.random.default_rng(2).normal(0, 0.3, (6, 5, clf.n)).astype(np.float32)
    p, _ = clf.classify(w)
    clf_raw = load_model("default")
    clf_raw.temperature = 1.0
    q, _ = clf_raw.classify(w)
    assert clf.temperature != 1.0
    assert np.allclose(p, apply_temperature(q, clf.temperature), atol=1e-5)
    assert np.allclose(clf.classify_one(w[0])[0], p[0], atol=1e-5)
