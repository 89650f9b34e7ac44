"""Behaviour modes: per cell and class, the clusters of directions of travel.

Per cell and class the directions are clustered into *behaviour modes* with
:func:`shared.bmap.circular.circular_modes` (bandwidth ``mode_merge_rad``/2, peaks closer than
``mode_merge_rad`` merge). A mode stores count, prior (share of the cell's windows), circular mean
θ, circular spread (sqrt(−2 ln R)), mean κ, mean class probability and the centroid of z — the
paper's "representative features of the cluster". Modes with fewer than ``min_mode_windows``
windows or less than ``min_mode_fraction`` of the cell are dropped. The mode table is a struct of
arrays (:data:`MODE_FIELDS`), sorted by cell then prior descending.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from shared.behaviour.windows import CLASSES
from shared.bmap.circular import circular_mean, circular_modes, circular_spread
from shared.bmap.records import WindowRecords

__all__ = ["MODE_FIELDS", "Mode", "cluster_modes"]


@dataclass(frozen=True)
class Mode:
    """One behaviour mode of a cell."""

    ix: int
    iy: int
    cls: str  # one of CLASSES
    count: int  # windows in the mode
    prior: float  # count / windows in the cell (all classes)
    theta: float  # circular mean direction of travel, rad, (−π, π], 0 = +x
    spread: float  # circular standard deviation of θ, rad
    kappa: float  # mean curvature, 1/m
    p_mean: float  # mean probability of cls over the mode's windows
    z: tuple[float, ...]  # centroid of the latents

    @property
    def class_index(self) -> int:
        return CLASSES.index(self.cls)

    def as_dict(self) -> dict[str, Any]:
        return {
            "ix": self.ix, "iy": self.iy, "cls": self.cls, "count": self.count, "prior": self.prior,
            "theta": self.theta, "spread": self.spread, "kappa": self.kappa, "p_mean": self.p_mean,
            "z": list(self.z),
        }


MODE_FIELDS = ("mode_cell", "mode_class", "mode_count", "mode_prior", "mode_theta", "mode_spread",
                "mode_kappa", "mode_p", "mode_z")


def cluster_modes(
    rec: WindowRecords, n_cells: int, *, merge_rad: float, min_windows: int, min_fraction: float
) -> dict[str, np.ndarray]:
    """Mode table (struct of arrays, sorted by cell then prior descending) from window records."""
    latent = rec.z.shape[1] if rec.z.ndim == 2 else 0
    cell_total = np.bincount(rec.cell, minlength=n_cells) if len(rec.cell) else np.zeros(n_cells, np.int64)
    rows: dict[str, list[Any]] = {k: [] for k in MODE_FIELDS}
    if len(rec.cell):
        key = rec.cell * 3 + rec.cls
        order = np.argsort(key, kind="stable")
        ks, starts = np.unique(key[order], return_index=True)
        ends = np.append(starts[1:], len(order))
        for kk, a, b in zip(ks, starts, ends, strict=False):
            sel = order[a:b]
            cell, c = int(kk // 3), int(kk % 3)
            total = int(cell_total[cell])
            if len(sel) < min_windows:
                continue
            labels = circular_modes(rec.theta[sel], merge_rad)
            for lab in range(int(labels.max()) + 1):
                m = sel[labels == lab]
                prior = len(m) / total
                if len(m) < min_windows or prior < min_fraction:
                    continue
                mean, r = circular_mean(rec.theta[m])
                rows["mode_cell"].append(cell)
                rows["mode_class"].append(c)
                rows["mode_count"].append(len(m))
                rows["mode_prior"].append(prior)
                rows["mode_theta"].append(mean)
                rows["mode_spread"].append(circular_spread(r))
                rows["mode_kappa"].append(float(rec.kappa[m].mean()))
                rows["mode_p"].append(float(rec.prob[m].mean()))
                rows["mode_z"].append(rec.z[m].mean(axis=0) if latent else np.zeros(0))
    table = {
        "mode_cell": np.asarray(rows["mode_cell"], np.int32),
        "mode_class": np.asarray(rows["mode_class"], np.int8),
        "mode_count": np.asarray(rows["mode_count"], np.int32),
        "mode_prior": np.asarray(rows["mode_prior"], np.float32),
        "mode_theta": np.asarray(rows["mode_theta"], np.float32),
        "mode_spread": np.asarray(rows["mode_spread"], np.float32),
        "mode_kappa": np.asarray(rows["mode_kappa"], np.float32),
        "mode_p": np.asarray(rows["mode_p"], np.float32),
        "mode_z": np.asarray(rows["mode_z"], np.float32).reshape(-1, latent),
    }
    order = np.lexsort((-table["mode_prior"], table["mode_cell"]))
    return {k: v[order] for k, v in table.items()}
