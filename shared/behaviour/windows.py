"""Window features, the paper's eq. (3) — one function for offline and online use.

A path sampled at arc-length step δs (default 0.1 m) is cut into windows of n (default 12)
consecutive samples. Window k is the 5×n array

    [x − x1, y − y1, cos θ, sin θ, κ]

where (x1, y1) is the window's first sample. Rows are in :data:`FEATURES` order.
"""

from __future__ import annotations

import numpy as np

from shared.planning.sampling import CLASSES  # the one definition: planning labels paths with it

FEATURES: tuple[str, ...] = ("x", "y", "cos", "sin", "kappa")
__all__ = ["CLASSES", "FEATURES", "WindowError", "sliding_windows", "window_end_indices", "window_features"]


class WindowError(ValueError):
    """Inputs cannot form windows (shapes, lengths, non-finite values)."""


def _check(x: np.ndarray, y: np.ndarray, theta: np.ndarray, kappa: np.ndarray) -> None:
    if not (x.ndim == y.ndim == theta.ndim == kappa.ndim == 1):
        raise WindowError("x, y, theta, kappa must be 1-D arrays")
    if not (len(x) == len(y) == len(theta) == len(kappa)):
        raise WindowError(f"length mismatch: x {len(x)}, y {len(y)}, theta {len(theta)}, kappa {len(kappa)}")
    for name, a in (("x", x), ("y", y), ("theta", theta), ("kappa", kappa)):
        if not np.all(np.isfinite(a)):
            raise WindowError(f"{name} contains NaN or inf")


def window_features(x: np.ndarray, y: np.ndarray, theta: np.ndarray, kappa: np.ndarray) -> np.ndarray:
    """One window from exactly n samples → float32 array of shape (5, n)."""
    x, y, theta, kappa = (np.asarray(a, dtype=np.float64) for a in (x, y, theta, kappa))
    _check(x, y, theta, kappa)
    out = np.empty((5, len(x)), dtype=np.float32)
    out[0] = x - x[0]
    out[1] = y - y[0]
    out[2] = np.cos(theta)
    out[3] = np.sin(theta)
    out[4] = kappa
    return out


def sliding_windows(
    x: np.ndarray, y: np.ndarray, theta: np.ndarray, kappa: np.ndarray, n: int = 12, stride: int = 1
) -> np.ndarray:
    """All windows of a sampled path → float32 array (N, 5, n); N = 0 if the path is shorter than n."""
    x, y, theta, kappa = (np.asarray(a, dtype=np.float64) for a in (x, y, theta, kappa))
    _check(x, y, theta, kappa)
    if n < 2 or stride < 1:
        raise WindowError(f"need n ≥ 2 and stride ≥ 1, got n={n}, stride={stride}")
    L = len(x)
    if L < n:
        return np.zeros((0, 5, n), dtype=np.float32)
    starts = np.arange(0, L - n + 1, stride)
    idx = starts[:, None] + np.arange(n)[None, :]
    w = np.empty((len(starts), 5, n), dtype=np.float32)
    w[:, 0] = x[idx] - x[starts][:, None]
    w[:, 1] = y[idx] - y[starts][:, None]
    w[:, 2] = np.cos(theta[idx])
    w[:, 3] = np.sin(theta[idx])
    w[:, 4] = kappa[idx]
    return w


def window_end_indices(length: int, n: int = 12, stride: int = 1) -> np.ndarray:
    """Index of each window's last sample, aligned with :func:`sliding_windows`."""
    if length < n:
        return np.zeros(0, dtype=np.int64)
    return np.arange(0, length - n + 1, stride) + n - 1
