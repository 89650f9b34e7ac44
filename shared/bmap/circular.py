"""Circular statistics of directions of travel (radians, 0 = +x, counter-clockwise).

:func:`circular_mean` gives the mean direction and the mean resultant length R,
:func:`circular_spread` the circular standard deviation sqrt(−2 ln R). :func:`circular_modes`
clusters directions into behaviour modes: peaks of a circular kernel density of θ (bandwidth
``merge_rad``/2 on a 72-bin histogram), each angle joining the peak uphill of its bin; peaks whose
member means are closer than ``merge_rad`` merge (closest pair first).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from shared.common.angles import wrap_upper

__all__ = ["TWO_PI", "angle_diff", "circular_mean", "circular_modes", "circular_spread", "wrap_angle"]

TWO_PI = 2.0 * math.pi


def wrap_angle(a: Any) -> Any:
    """Angle(s) wrapped to (−π, π] (:func:`shared.common.angles.wrap_upper`)."""
    return wrap_upper(a)


def circular_mean(theta: np.ndarray, weights: np.ndarray | None = None) -> tuple[float, float]:
    """(mean direction in (−π, π], mean resultant length R in [0, 1])."""
    t = np.asarray(theta, float)
    w = np.ones_like(t) if weights is None else np.asarray(weights, float)
    if len(t) == 0 or w.sum() <= 0:
        return 0.0, 0.0
    c = float(np.sum(w * np.cos(t)) / w.sum())
    s = float(np.sum(w * np.sin(t)) / w.sum())
    return float(math.atan2(s, c)), float(min(1.0, math.hypot(c, s)))


def circular_spread(r: float) -> float:
    """Circular standard deviation sqrt(−2 ln R) (radians)."""
    return float(math.sqrt(max(0.0, -2.0 * math.log(max(r, 1e-12)))))


def angle_diff(a: Any, b: Any) -> Any:
    """|a − b| on the circle, in [0, π]."""
    return np.abs(wrap_angle(np.asarray(a, float) - np.asarray(b, float)))


def circular_modes(theta: np.ndarray, merge_rad: float, bins: int = 72) -> np.ndarray:
    """Cluster directions: label per angle (0..k−1) by the peaks of a circular kernel density.

    Each angle joins the density peak uphill of its histogram bin; peaks whose member means
    are closer than ``merge_rad`` are merged (closest pair first).
    """
    t = np.mod(np.asarray(theta, float), TWO_PI)
    if len(t) == 0:
        return np.zeros(0, dtype=np.int64)
    width = TWO_PI / bins
    b = np.minimum((t / width).astype(np.int64), bins - 1)
    h = np.bincount(b, minlength=bins).astype(float)
    sigma = max(0.5, 0.5 * merge_rad / width)
    half = min(bins // 2, int(math.ceil(3 * sigma)))
    offs = np.arange(-half, half + 1)
    kern = np.exp(-0.5 * (offs / sigma) ** 2)
    d = np.zeros(bins)
    for o, k in zip(offs, kern, strict=False):
        d += k * np.roll(h, o)
    idx = np.arange(bins)
    left, right = np.roll(d, 1), np.roll(d, -1)
    nxt = idx.copy()
    up_r = (right > d) & (right >= left)
    up_l = (left > d) & ~up_r
    nxt[up_r] = (idx[up_r] + 1) % bins
    nxt[up_l] = (idx[up_l] - 1) % bins
    for _ in range(int(math.ceil(math.log2(bins))) + 2):
        nxt = nxt[nxt]
    peaks, labels = np.unique(nxt[b], return_inverse=True)
    groups = [np.flatnonzero(labels == k) for k in range(len(peaks))]
    means = [circular_mean(t[g])[0] for g in groups]
    while len(groups) > 1:
        best = None
        for i in range(len(groups)):
            for j in range(i + 1, len(groups)):
                dd = float(angle_diff(means[i], means[j]))
                if dd < merge_rad and (best is None or dd < best[0]):
                    best = (dd, i, j)
        if best is None:
            break
        _, i, j = best
        groups[i] = np.concatenate([groups[i], groups[j]])
        means[i] = circular_mean(t[groups[i]])[0]
        del groups[j], means[j]
    out = np.empty(len(t), dtype=np.int64)
    for k, g in enumerate(groups):
        out[g] = k
    return out
