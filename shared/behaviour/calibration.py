"""Confidence calibration of the behaviour classifier: soft targets over the labels' ambiguous
band, expected calibration error (ECE), and temperature scaling fitted on held-out windows.

The geometric labels call a window a turn when its heading change |Δθ| ≥ ``turn_threshold_rad``
(0.12) and straight when |Δθ| ≤ ``straight_threshold_rad`` (0.06); in between it is *ambiguous* and
not trained on. A calibrated classifier should say so: :func:`soft_targets` gives every window a
target distribution — one-hot outside the band, and inside it a linear share between straight and
the turn of Δθ's sign (Δθ = 0.09 → ½ straight, ½ turn). :func:`expected_calibration_error` compares,
in bins of the predicted confidence (the largest probability), the mean confidence with the mean
target probability of the predicted class — over every window, the ambiguous band included.
:func:`fit_temperature` finds T > 0 minimising the cross-entropy of softmax(log p / T) against the
soft targets on held-out windows (a one-parameter, order-preserving recalibration: it never
changes the predicted class).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from shared.behaviour.labels import heading_change

LEFT, RIGHT, STRAIGHT = 0, 1, 2


def soft_targets(dtheta: np.ndarray, turn_threshold: float = 0.12, straight_threshold: float = 0.06) -> np.ndarray:
    """(N, 3) target distributions (left, right, straight) from window heading changes (radians)."""
    d = np.asarray(dtheta, float)
    a = np.abs(d)
    turn = np.clip((a - straight_threshold) / max(turn_threshold - straight_threshold, 1e-12), 0.0, 1.0)
    out = np.zeros((len(d), 3))
    out[:, STRAIGHT] = 1.0 - turn
    out[:, LEFT] = np.where(d > 0, turn, 0.0)
    out[:, RIGHT] = np.where(d <= 0, turn, 0.0)
    return out


def window_targets(windows: np.ndarray, turn_threshold: float = 0.12, straight_threshold: float = 0.06) -> np.ndarray:
    """Soft targets of (N, 5, n) feature windows (their own heading change, as the geometric labels)."""
    return soft_targets(heading_change(np.asarray(windows, np.float32)), turn_threshold, straight_threshold)


def expected_calibration_error(probs: np.ndarray, targets: np.ndarray, bins: int = 15) -> dict[str, Any]:
    """ECE of class probabilities ``probs`` (N, 3) against (soft) ``targets`` (N, 3): Σ_b (n_b/N)·|conf_b − acc_b|
    with conf = the largest probability, acc = the target probability of that class, equal-width bins."""
    p = np.asarray(probs, float)
    t = np.asarray(targets, float)
    if len(p) == 0:
        return {"ece": None, "windows": 0, "bins": []}
    k = p.argmax(1)
    conf = p[np.arange(len(p)), k]
    acc = t[np.arange(len(t)), k]
    edges = np.linspace(0.0, 1.0, bins + 1)
    idx = np.clip(np.digitize(conf, edges[1:-1]), 0, bins - 1)
    ece = 0.0
    table = []
    for b in range(bins):
        m = idx == b
        if not m.any():
            continue
        gap = abs(float(conf[m].mean()) - float(acc[m].mean()))
        ece += m.mean() * gap
        table.append({"lo": round(float(edges[b]), 3), "hi": round(float(edges[b + 1]), 3), "windows": int(m.sum()),
                      "confidence": round(float(conf[m].mean()), 4), "accuracy": round(float(acc[m].mean()), 4)})
    return {"ece": round(float(ece), 4), "windows": int(len(p)), "bins": table}


def apply_temperature(probs: np.ndarray, temperature: float) -> np.ndarray:
    """softmax(log p / T): the same ranking, sharper (T < 1) or softer (T > 1)."""
    lp = np.log(np.clip(np.asarray(probs, float), 1e-12, 1.0)) / float(temperature)
    lp -= lp.max(axis=-1, keepdims=True)
    e = np.exp(lp)
    return e / e.sum(axis=-1, keepdims=True)


def fit_temperature(probs: np.ndarray, targets: np.ndarray, lo: float = 0.05, hi: float = 20.0) -> float:
    """T minimising the mean cross-entropy of :func:`apply_temperature` against ``targets`` (golden-section
    search on log T; the loss is convex in 1/T)."""
    t = np.asarray(targets, float)

    def loss(log_t: float) -> float:
        q = apply_temperature(probs, float(np.exp(log_t)))
        return float(-(t * np.log(np.clip(q, 1e-12, 1.0))).sum(1).mean())

    a, b = np.log(lo), np.log(hi)
    g = (np.sqrt(5.0) - 1.0) / 2.0
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = loss(c), loss(d)
    for _ in range(60):
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = loss(c)
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = loss(d)
    return float(np.exp((a + b) / 2.0))
