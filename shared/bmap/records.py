"""Window records: every window of the synthetic paths, located in a cell and classified.

Every window (n samples, stride ``window_stride``) is classified with the model (windows ending
in a cell that already has ``max_windows_per_cell`` are skipped) and assigned to the cell of its
last sample with its class (argmax), its direction of travel θ in that cell (circular mean of the
headings of its samples inside the cell, 0 = +x), the mean curvature κ of those samples, and its
latent z. Records are build data only: the artefact never stores windows.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from shared.bmap.grid import SquareGrid
from shared.planning.sampling import SampledPath

__all__ = ["WindowRecords", "classify_paths", "path_windows_in_cells", "progress_bar"]


@dataclass
class WindowRecords:
    """Per-window build data (never stored in the artefact)."""

    cell: np.ndarray  # int64 flat cell of the window's last sample
    theta: np.ndarray  # float64 circular mean heading of the window's samples in that cell
    kappa: np.ndarray  # float64 mean curvature of those samples
    cls: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    prob: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))  # probability of cls
    z: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), np.float32))

    @classmethod
    def concat(cls, parts: list[WindowRecords], latent: int) -> WindowRecords:
        if not parts:
            return cls(np.zeros(0, np.int64), np.zeros(0), np.zeros(0), np.zeros(0, np.int64),
                       np.zeros(0, np.float32), np.zeros((0, latent), np.float32))
        return cls(*(np.concatenate([getattr(p, f) for p in parts]) for f in ("cell", "theta", "kappa", "cls", "prob", "z")))


def path_windows_in_cells(
    path: SampledPath, grid: SquareGrid, n: int, stride: int = 1
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Windows of one path with their cell data.

    Returns ``(windows (N,5,n) float32, cell (N,), theta (N,), kappa (N,))``: the flat cell of
    each window's last sample (-1 outside the grid), and the circular-mean heading and mean
    curvature of the window's samples that lie in that cell.
    """
    from shared.behaviour.windows import sliding_windows

    w = sliding_windows(path.x, path.y, path.theta, path.kappa, n, stride)
    if len(w) == 0:
        return w, np.zeros(0, np.int64), np.zeros(0), np.zeros(0)
    sc = grid.flat_index(path.x, path.y)
    starts = np.arange(0, len(path.x) - n + 1, stride)
    idx = starts[:, None] + np.arange(n)[None, :]
    cw = sc[idx]
    last = cw[:, -1]
    mask = cw == last[:, None]
    th = path.theta[idx]
    c = np.where(mask, np.cos(th), 0.0).sum(axis=1)
    s = np.where(mask, np.sin(th), 0.0).sum(axis=1)
    theta = np.arctan2(s, c)
    kappa = np.where(mask, path.kappa[idx], 0.0).sum(axis=1) / mask.sum(axis=1)
    return w, last.astype(np.int64), theta, kappa


def classify_paths(
    paths: list[SampledPath], grid: SquareGrid, model: Any, *, stride: int = 1, chunk: int = 65536,
    progress: bool = False, counts: np.ndarray | None = None, cap: int = 0,
) -> WindowRecords:
    """Window, locate and classify every window of ``paths`` (windows in invalid cells dropped).

    With ``counts`` (windows per cell so far, updated in place) and ``cap`` > 0, windows of a
    path that end in a cell already holding ``cap`` windows are not classified (saves work in
    corridors every path crosses; ``cap`` is far above the coverage target)."""
    n = int(getattr(model, "n", 12))
    latent = int(getattr(model, "latent", 5))
    valid = grid.valid
    parts: list[WindowRecords] = []
    buf_w: list[np.ndarray] = []
    buf: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    size = 0
    bar = progress_bar(progress, len(paths), "classify", "path")

    def flush() -> None:
        nonlocal size
        if not buf_w:
            return
        w = np.concatenate(buf_w)
        cell = np.concatenate([b[0] for b in buf])
        theta = np.concatenate([b[1] for b in buf])
        kappa = np.concatenate([b[2] for b in buf])
        probs, z = model.classify(w)
        probs = np.asarray(probs, np.float32)
        k = probs.argmax(axis=1)
        parts.append(WindowRecords(cell, theta, kappa, k.astype(np.int64), probs[np.arange(len(k)), k],
                                   np.asarray(z, np.float32).reshape(len(k), -1)))
        buf_w.clear()
        buf.clear()
        size = 0

    for p in paths:
        w, cell, theta, kappa = path_windows_in_cells(p, grid, n, stride)
        keep = cell >= 0
        keep[keep] = valid[cell[keep]]
        if counts is not None:
            if cap > 0:
                keep[keep] = counts[cell[keep]] < cap
            np.add.at(counts, cell[keep], 1)
        if keep.any():
            buf_w.append(w[keep])
            buf.append((cell[keep], theta[keep], kappa[keep]))
            size += int(keep.sum())
        if size >= chunk:
            flush()
        if bar is not None:
            bar.update(1)
    flush()
    if bar is not None:
        bar.close()
    return WindowRecords.concat(parts, latent)


def progress_bar(progress: bool, total: int, desc: str, unit: str) -> Any:
    if not progress:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, disable=not sys.stderr.isatty(), leave=False)
