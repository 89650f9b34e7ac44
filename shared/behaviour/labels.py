"""Window labels: which behaviour (left / right / straight) a window of a path shows.

Two protocols:

``paper``
    Every window inherits the class of the path it was cut from, as the authors did
    (a "left" path's straight approach and exit are labelled "left" too). On the cross
    map this is what the paper's accuracies (0.884 / 0.883 / 0.768) measure.

``geometric`` (default)
    A window's label comes from its own heading change Δθ = θ_n − θ_1 (the sum of the
    wrapped sample-to-sample heading differences, so it also works on windows that only
    carry cos θ / sin θ):

    * Δθ ≥ +turn_threshold_rad  → ``left``
    * Δθ ≤ −turn_threshold_rad  → ``right``
    * |Δθ| ≤ straight_threshold_rad → ``straight``
    * otherwise → :data:`AMBIGUOUS` (−1): excluded from training and from scoring,
      and counted in every report.

    Defaults (``settings.windows``): turn 0.12 rad (6.9°), straight 0.06 rad (3.4°) over
    a window of n = 12 samples at δs = 0.1 m, i.e. a mean curvature of 0.109 m⁻¹ for a
    turn and at most 0.055 m⁻¹ for straight.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from shared.behaviour.windows import CLASSES
from shared.common.angles import wrap_array

LEFT, RIGHT, STRAIGHT = 0, 1, 2
AMBIGUOUS = -1
PROTOCOLS: tuple[str, ...] = ("geometric", "paper")
Protocol = Literal["geometric", "paper"]


class LabelError(ValueError):
    """Bad label protocol, thresholds or inputs."""


def _thresholds(turn_threshold: float | None, straight_threshold: float | None) -> tuple[float, float]:
    if turn_threshold is None or straight_threshold is None:
        from shared.settings import get_settings

        w = get_settings().windows
        turn_threshold = w.turn_threshold_rad if turn_threshold is None else turn_threshold
        straight_threshold = w.straight_threshold_rad if straight_threshold is None else straight_threshold
    if not (0 < straight_threshold <= turn_threshold):
        raise LabelError(
            f"need 0 < straight_threshold ≤ turn_threshold, got straight={straight_threshold}, turn={turn_threshold}"
        )
    return float(turn_threshold), float(straight_threshold)


def heading_change(windows: np.ndarray) -> np.ndarray:
    """Δθ of each window (N, 5, n) from its cos/sin rows: sum of wrapped successive differences."""
    w = np.asarray(windows)
    if w.ndim == 2:
        w = w[None]
    if w.ndim != 3 or w.shape[1] != 5:
        raise LabelError(f"windows must have shape (N, 5, n), got {np.shape(windows)}")
    th = np.arctan2(w[:, 3].astype(np.float64), w[:, 2].astype(np.float64))
    d = np.diff(th, axis=1)
    d = wrap_array(d)
    return d.sum(axis=1)


def labels_from_heading_change(
    dtheta: np.ndarray, turn_threshold: float | None = None, straight_threshold: float | None = None
) -> np.ndarray:
    """Geometric labels from heading changes (radians) → int64 array of LEFT/RIGHT/STRAIGHT/AMBIGUOUS."""
    turn, straight = _thresholds(turn_threshold, straight_threshold)
    d = np.asarray(dtheta, dtype=np.float64)
    out = np.full(d.shape, AMBIGUOUS, dtype=np.int64)
    out[d >= turn] = LEFT
    out[d <= -turn] = RIGHT
    out[np.abs(d) <= straight] = STRAIGHT
    return out


def geometric_labels(
    windows: np.ndarray, turn_threshold: float | None = None, straight_threshold: float | None = None
) -> np.ndarray:
    """Geometric labels of windows (N, 5, n)."""
    return labels_from_heading_change(heading_change(windows), turn_threshold, straight_threshold)


def paper_labels(path_label: int, count: int) -> np.ndarray:
    """Paper labels: ``count`` windows of a path of class ``path_label`` all get that class."""
    if path_label not in (LEFT, RIGHT, STRAIGHT):
        raise LabelError(
            f"the paper protocol needs labelled paths (0..2 = {CLASSES}); got label {path_label} "
            "(random paths have no class: use --labels geometric)"
        )
    return np.full(int(count), int(path_label), dtype=np.int64)


def window_labels(
    windows: np.ndarray,
    protocol: str,
    path_label: int | None = None,
    turn_threshold: float | None = None,
    straight_threshold: float | None = None,
) -> np.ndarray:
    """Labels of the windows of one path under ``protocol``."""
    if protocol == "geometric":
        return geometric_labels(windows, turn_threshold, straight_threshold)
    if protocol == "paper":
        if path_label is None:
            raise LabelError("the paper protocol needs the path's label")
        return paper_labels(path_label, len(windows))
    raise LabelError(f"unknown label protocol {protocol!r}; choose one of {', '.join(PROTOCOLS)}")


def class_counts(labels: np.ndarray) -> dict[str, int]:
    """{"left": …, "right": …, "straight": …, "ambiguous": …}."""
    lab = np.asarray(labels)
    out = {c: int(np.sum(lab == i)) for i, c in enumerate(CLASSES)}
    out["ambiguous"] = int(np.sum(lab == AMBIGUOUS))
    return out
