"""Angle wrapping, written once: scalars and arrays to [−π, π) (:func:`wrap`, :func:`wrap_array`), or to (−π, π]
(:func:`wrap_upper`)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def wrap(a: float) -> float:
    """``a`` wrapped to [−π, π)."""
    return (a + math.pi) % (2 * math.pi) - math.pi


def wrap_array(a: Any) -> np.ndarray:
    """Element-wise :func:`wrap` of an array (or anything ``np.asarray`` takes)."""
    return (np.asarray(a, dtype=float) + np.pi) % (2 * np.pi) - np.pi


def wrap_upper(a: Any) -> np.ndarray:
    """Element-wise wrap to (−π, π] (the circular statistics' convention: +π stays +π)."""
    return np.pi - np.mod(np.pi - np.asarray(a, float), 2 * np.pi)


def angle_diff(a: Any, b: Any) -> Any:
    """Signed smallest difference ``a − b`` (scalars or arrays)."""
    return wrap_array(np.asarray(a) - np.asarray(b))
