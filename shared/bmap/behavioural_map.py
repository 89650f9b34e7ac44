"""Behavioural map: per grid cell, the behaviour modes of people walking through it.

Build (:func:`build_behavioural_map`):

1. A :class:`~shared.bmap.grid.SquareGrid` over the map (``settings.bmap.cell_m``); cells with
   less free area than ``min_free_fraction`` are excluded. A valid cell is *reachable* when
   at least ``reachable_min_fraction`` of it lies in the free space shrunk by the roadmap
   clearance and a random point there sees a node of the largest roadmap component (the
   only places synthetic paths go). Coverage is measured over reachable cells.
2. Synthetic paths in rounds. Round 0: random start/goal pairs over the whole floor
   (:func:`shared.planning.paths.generate_random_paths`, every core), plus pairs between named
   places if the map has two or more; sized for ``mean_windows_per_cell`` windows per
   reachable cell on small maps (on large maps at most 200 paths beyond twice the coverage
   target); then the same numbers of random and place pairs again on a roadmap of each of
   ``population_clearances_m`` (own seeds): the population also holds people who keep further
   from walls, with wider turns (not in the paper, whose paths all come from one roadmap).
   Each later round aims short paths (:func:`shared.planning.paths.plan_path`, the same
   roadmap + G2 spline, in a process pool when worth it) at the reachable cells that still
   have fewer than ``min_samples_per_cell`` windows (at most one per 3 × 3 block per round:
   a path ending in a cell also crosses its neighbours): goal inside the cell, start in a
   reachable cell 1.5–5 cells away; 1, 2, 4, … paths per cell per round, sized by what
   earlier aimed paths really left there. Rounds stop when every reachable cell is covered
   or at ``max_rounds`` / ``max_paths``; an uncovered cell that smooth paths (almost) never
   end in (at least 4 aimed paths failed, 3 in 4 or more) is reported in
   ``coverage['unplannable_cells']`` and no longer counted as reachable.
3. Every window (n samples, stride ``window_stride``) is classified with the model (windows
   ending in a cell that already has ``max_windows_per_cell`` are skipped) and
   assigned to the cell of its last sample with its class (argmax), its direction of travel
   θ in that cell (circular mean of the headings of its samples inside the cell, 0 = +x),
   the mean curvature κ of those samples, and its latent z.
4. Per cell and class the directions are clustered into *behaviour modes*: peaks of a
   circular kernel density of θ (bandwidth ``mode_merge_rad``/2), each window joining the
   peak uphill of it; peaks closer than ``mode_merge_rad`` merge. A mode stores count,
   prior (share of the cell's windows), circular mean θ, circular spread
   (sqrt(−2 ln R)), mean κ, mean class probability and the centroid of z — the paper's
   "representative features of the cluster". Modes with fewer than ``min_mode_windows``
   windows or less than ``min_mode_fraction`` of the cell are dropped.

Artefact (:meth:`BehaviouralMap.save` / :meth:`BehaviouralMap.load`): one compressed
``.npz`` with the grid's free fractions, per-cell class counts and the mode table, plus a
JSON header (format name, version, grid geometry, coverage, map hash, model id, build
parameters). No windows are stored. ``load`` refuses another format version, and — when
given — a different map or model, with a message saying what to rebuild.
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import shapely

from shared.bmap.grid import SquareGrid, grid_from_json
from shared.maps.model import FloorMap
from shared.planning.sampling import PathSet, SampledPath
from shared.behaviour.windows import CLASSES

FORMAT = "humanav.behavioural_map"
FORMAT_VERSION = 1
TWO_PI = 2.0 * math.pi


class BehaviouralMapError(ValueError):
    """A behavioural map cannot be built, read, or used with the given map / model."""


class WindowModel(Protocol):
    """What the build needs from a classifier (see :mod:`shared.behaviour.classifier`)."""

    n: int

    def classify(self, windows: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...


# ---------------------------------------------------------------------- model identity
def model_identity(model: Any) -> str:
    """A stable id of a classifier: its metadata ``model_id``/``id`` if it has one, else the
    sha256 of its weights file and its input/output contract (n, features, classes, net config),
    else of its metadata."""
    for attr in ("model_id", "id"):
        v = getattr(model, attr, None)
        if isinstance(v, str) and v:
            return v
    meta = getattr(model, "meta", None) or {}
    for key in ("model_id", "id", "hash"):
        v = meta.get(key)
        if isinstance(v, str) and v:
            return v
    d = meta.get("_dir")
    h = hashlib.sha256()
    if d and (Path(d) / "weights.pt").is_file():
        # what determines the classification: the weights and the input/output contract
        # (metrics or notes added to metadata.json later do not change the id)
        h.update((Path(d) / "weights.pt").read_bytes())
        contract = {k: meta.get(k) for k in ("n", "features", "classes", "net_config")}
        h.update(json.dumps(contract, sort_keys=True, default=str).encode())
        return h.hexdigest()
    if meta:
        h.update(json.dumps({k: v for k, v in meta.items() if not k.startswith("_")}, sort_keys=True, default=str).encode())
        return h.hexdigest()
    raise BehaviouralMapError(f"cannot identify the model {model!r}: it has no model_id and no metadata")


def model_name(model: Any) -> str:
    meta = getattr(model, "meta", None) or {}
    d = meta.get("_dir")
    if d:
        return Path(d).name
    return str(meta.get("name", getattr(model, "name", "")))


# ---------------------------------------------------------------------- circular statistics
def wrap_angle(a: Any) -> Any:
    """Angle(s) wrapped to (−π, π]."""
    return np.pi - np.mod(np.pi - np.asarray(a, float), TWO_PI)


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
    for o, k in zip(offs, kern):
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


# ---------------------------------------------------------------------- window records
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
    bar = _bar(progress, len(paths), "classify", "path")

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


def _bar(progress: bool, total: int, desc: str, unit: str) -> Any:
    if not progress:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, disable=not sys.stderr.isatty(), leave=False)


# ---------------------------------------------------------------------- modes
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


_MODE_FIELDS = ("mode_cell", "mode_class", "mode_count", "mode_prior", "mode_theta", "mode_spread",
                "mode_kappa", "mode_p", "mode_z")


def cluster_modes(
    rec: WindowRecords, n_cells: int, *, merge_rad: float, min_windows: int, min_fraction: float
) -> dict[str, np.ndarray]:
    """Mode table (struct of arrays, sorted by cell then prior descending) from window records."""
    latent = rec.z.shape[1] if rec.z.ndim == 2 else 0
    cell_total = np.bincount(rec.cell, minlength=n_cells) if len(rec.cell) else np.zeros(n_cells, np.int64)
    rows: dict[str, list[Any]] = {k: [] for k in _MODE_FIELDS}
    if len(rec.cell):
        key = rec.cell * 3 + rec.cls
        order = np.argsort(key, kind="stable")
        ks, starts = np.unique(key[order], return_index=True)
        ends = np.append(starts[1:], len(order))
        for kk, a, b in zip(ks, starts, ends):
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


# ---------------------------------------------------------------------- the artefact
@dataclass(eq=False)
class BehaviouralMap:
    """Grid + per-cell behaviour modes, tied to one map (hash) and one model (id)."""

    grid: SquareGrid
    map_hash: str
    model_id: str
    modes: dict[str, np.ndarray]  # struct of arrays, see _MODE_FIELDS
    class_counts: np.ndarray  # (n_cells, 3) windows per cell and class
    reach_fraction: np.ndarray  # (n_cells,) reachable fraction of each cell
    coverage: dict[str, Any]
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self._offsets = np.searchsorted(self.modes["mode_cell"], np.arange(self.grid.n_cells + 1)).astype(np.int64)

    # ------------------------------------------------------------------ identity
    @property
    def map_name(self) -> str:
        return str(self.meta.get("map_name", ""))

    @property
    def bmap_id(self) -> str:
        """sha256 of the content (grid, modes, counts, map hash, model id); timestamps excluded."""
        cached = getattr(self, "_id", None)
        if cached is None:
            h = hashlib.sha256()
            head = {"format": FORMAT, "version": FORMAT_VERSION, "grid": self.grid.to_json(),
                    "map_hash": self.map_hash, "model_id": self.model_id}
            h.update(json.dumps(head, sort_keys=True).encode())
            for k in _MODE_FIELDS:
                h.update(np.ascontiguousarray(self.modes[k]).tobytes())
            h.update(np.ascontiguousarray(self.class_counts, np.int32).tobytes())
            cached = h.hexdigest()
            self._id = cached
        return cached

    @property
    def n_modes(self) -> int:
        return int(len(self.modes["mode_cell"]))

    @property
    def latent(self) -> int:
        return int(self.modes["mode_z"].shape[1])

    # ------------------------------------------------------------------ queries
    def _mode(self, i: int) -> Mode:
        m = self.modes
        ix, iy = (int(v) for v in self.grid.unflat(int(m["mode_cell"][i])))
        return Mode(
            ix=ix, iy=iy, cls=CLASSES[int(m["mode_class"][i])], count=int(m["mode_count"][i]),
            prior=float(m["mode_prior"][i]), theta=float(m["mode_theta"][i]), spread=float(m["mode_spread"][i]),
            kappa=float(m["mode_kappa"][i]), p_mean=float(m["mode_p"][i]),
            z=tuple(float(v) for v in m["mode_z"][i]),
        )

    def mode_indices(self, cell: int) -> range:
        if not 0 <= cell < self.grid.n_cells:
            return range(0)
        return range(int(self._offsets[cell]), int(self._offsets[cell + 1]))

    def modes_in_cell(self, ix: int, iy: int) -> list[Mode]:
        """Modes of cell (ix, iy), most likely first; [] outside the grid or without modes."""
        cell = int(self.grid.flat(ix, iy))
        return [self._mode(i) for i in self.mode_indices(cell)]

    def modes_at(self, x: float, y: float) -> list[Mode]:
        """Modes of the cell containing (x, y), most likely first; [] outside the grid."""
        ix, iy = self.grid.index(x, y)
        return self.modes_in_cell(int(ix), int(iy))

    def dominant_class(self) -> np.ndarray:
        """(n_cells,) index of the most frequent class per cell, −1 without windows."""
        tot = self.class_counts.sum(axis=1)
        return np.where(tot > 0, self.class_counts.argmax(axis=1), -1)

    def summary(self) -> dict[str, Any]:
        return {
            "bmap_id": self.bmap_id, "map_name": self.map_name, "map_hash": self.map_hash,
            "model_id": self.model_id, "grid": self.grid.to_json(), "modes": self.n_modes,
            "cells_with_modes": int(np.count_nonzero(np.diff(self._offsets))),
            "coverage": self.coverage,
        }

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | Path) -> Path:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        header = {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "grid": self.grid.to_json(),
            "map_hash": self.map_hash,
            "model_id": self.model_id,
            "bmap_id": self.bmap_id,
            "coverage": self.coverage,
            "meta": self.meta,
        }
        tmp = p.with_name(p.name + ".tmp.npz")
        np.savez_compressed(
            tmp,
            header=np.frombuffer(json.dumps(header, sort_keys=True).encode(), dtype=np.uint8),
            free_fraction=self.grid.free_fraction.astype(np.float32),
            reach_fraction=self.reach_fraction.astype(np.float32),
            class_counts=self.class_counts.astype(np.int32),
            **self.modes,
        )
        tmp.replace(p)
        return p

    @classmethod
    def load(cls, path: str | Path, *, fmap: FloorMap | None = None, model_id: str | None = None) -> BehaviouralMap:
        """Read an artefact; with ``fmap`` / ``model_id`` refuse one built for another map / model."""
        p = Path(path)
        if not p.is_file():
            raise BehaviouralMapError(
                f"behavioural map {p} does not exist (build one with `humanav bmap build --map MAP --out {p}`)"
            )
        try:
            with np.load(p, allow_pickle=False) as z:
                header = json.loads(bytes(z["header"]).decode())
                arrays = {k: z[k] for k in z.files if k != "header"}
        except Exception as exc:  # noqa: BLE001
            raise BehaviouralMapError(f"behavioural map {p}: unreadable ({exc})") from exc
        if header.get("format") != FORMAT:
            raise BehaviouralMapError(f"{p} is not a behavioural map (format {header.get('format')!r})")
        if header.get("version") != FORMAT_VERSION:
            raise BehaviouralMapError(
                f"behavioural map {p}: format version {header.get('version')}, this code reads version "
                f"{FORMAT_VERSION}; rebuild it with `humanav bmap build`"
            )
        meta = header.get("meta", {})
        if fmap is not None and fmap.content_hash() != header["map_hash"]:
            raise BehaviouralMapError(
                f"behavioural map {p} was built for map {meta.get('map_name', '?')!r} (hash "
                f"{header['map_hash'][:12]}…), not for map {fmap.name!r} (hash {fmap.content_hash()[:12]}…); "
                f"rebuild it with `humanav bmap build --map {fmap.name} --out {p}`"
            )
        if model_id is not None and model_id != header["model_id"]:
            raise BehaviouralMapError(
                f"behavioural map {p} was built with model {meta.get('model_name', '?')!r} (id "
                f"{header['model_id'][:12]}…), not with the given model (id {model_id[:12]}…); rebuild it "
                "with `humanav bmap build --model NAME` or use the model it was built with"
            )
        try:
            grid = grid_from_json(header["grid"], arrays["free_fraction"])
            modes = {k: arrays[k] for k in _MODE_FIELDS}
            bm = cls(
                grid=grid, map_hash=header["map_hash"], model_id=header["model_id"], modes=modes,
                class_counts=arrays["class_counts"].astype(np.int64), reach_fraction=arrays["reach_fraction"],
                coverage=header.get("coverage", {}), meta=meta,
            )
        except (KeyError, ValueError) as exc:
            raise BehaviouralMapError(f"behavioural map {p}: malformed content ({exc})") from exc
        if bm.bmap_id != header.get("bmap_id"):
            raise BehaviouralMapError(f"behavioural map {p}: content does not match its id (corrupted file?)")
        return bm


def default_bmap_path(map_name: str) -> Path:
    """Where the shipped behavioural map of a bundled map lives: ``models/bmaps/<name>.npz``."""
    from shared.settings import REPO_ROOT

    return REPO_ROOT / "models" / "bmaps" / f"{Path(str(map_name)).stem}.npz"


# ---------------------------------------------------------------------- build
@dataclass
class Reachability:
    """Which cells synthetic paths can reach, and known-good points inside each of them."""

    fraction: np.ndarray  # (n_cells,) reachable share of each cell's area
    reachable: np.ndarray  # (n_cells,) bool
    points: dict[int, np.ndarray]  # cell -> (k, 2) points that see a node of the largest roadmap component


def reachability(grid: SquareGrid, prm: Any, *, min_fraction: float, seed: int = 0, candidates: int = 24) -> Reachability:
    """A valid cell is reachable when at least ``min_fraction`` of it lies in the roadmap's
    inflated free space and one of ``candidates`` random points there sees a node of the
    largest roadmap component (what :meth:`shared.planning.prm.PRM.random_free_points` demands)."""
    geom = prm.checker.geom
    n = grid.n_cells
    x0 = grid.origin_x + (np.arange(n) % grid.nx) * grid.cell_m
    y0 = grid.origin_y + (np.arange(n) // grid.nx) * grid.cell_m
    boxes = shapely.box(x0, y0, x0 + grid.cell_m, y0 + grid.cell_m)
    tree = shapely.STRtree(boxes)
    hit = np.unique(tree.query(shapely.get_parts(geom), predicate="intersects")[1])
    hit = hit[grid.valid[hit]]
    frac = np.zeros(n)
    pieces = shapely.intersection(boxes[hit], geom) if len(hit) else np.zeros(0, object)
    if len(hit):
        frac[hit] = np.clip(shapely.area(pieces) / grid.cell_m**2, 0.0, 1.0)
    ok = frac[hit] >= max(min_fraction, 1e-9)
    hit, pieces = hit[ok], pieces[ok]
    points: dict[int, np.ndarray] = {}
    if len(hit):
        shapely.prepare(pieces)
        rng = np.random.default_rng([seed, 7])
        k = candidates
        px = x0[hit][:, None] + rng.uniform(0, grid.cell_m, (len(hit), k))
        py = y0[hit][:, None] + rng.uniform(0, grid.cell_m, (len(hit), k))
        inside = shapely.contains_xy(np.repeat(pieces[:, None], k, axis=1), px, py)
        ci, cj = np.nonzero(inside)
        pts = np.column_stack([px[ci, cj], py[ci, cj]])
        lid = np.flatnonzero(prm.components == 0)
        from scipy.spatial import cKDTree

        _, j = cKDTree(prm.nodes[lid]).query(pts, k=1)
        vis = prm.checker.segments_clear(pts, prm.nodes[lid[j]]) if len(pts) else np.zeros(0, bool)
        for row in np.unique(ci[vis]):
            points[int(hit[row])] = pts[vis & (ci == row)]
    reachable = np.zeros(n, bool)
    reachable[list(points)] = True
    return Reachability(frac, reachable, points)


def reachable_fraction(fmap: FloorMap, grid: SquareGrid, prm: Any) -> np.ndarray:
    """Per cell, the share of its area in the roadmap's inflated free space (valid cells only)."""
    return reachability(grid, prm, min_fraction=0.0).fraction


# process pool for aimed paths (spawn; each worker rebuilds the same cached roadmap)
_AIM: dict[str, Any] = {}


def _aim_init(fmap: FloorMap) -> None:
    from shared.planning.paths import get_prm

    _AIM["prm"] = get_prm(fmap)


def _aim_plan(pairs: np.ndarray) -> list[tuple[np.ndarray, ...] | None]:
    from shared.planning.paths import PathError, plan_path

    out: list[tuple[np.ndarray, ...] | None] = []
    for sx, sy, gx, gy in pairs:
        try:
            p = plan_path(_AIM["prm"], (sx, sy), (gx, gy))
        except (PathError, ValueError):
            out.append(None)
            continue
        out.append((p.s, p.x, p.y, p.theta, p.kappa))
    return out


class _AimedPlanner:
    """Plans (start, goal) pairs with :func:`shared.planning.paths.plan_path`, in-process or in a pool
    created once per build when a round is long enough to pay for it."""

    def __init__(self, fmap: FloorMap, prm: Any, workers: int | None, progress: bool) -> None:
        import os

        self.fmap, self.prm, self.progress = fmap, prm, progress
        self.workers = max(1, int(workers if workers is not None else (os.cpu_count() or 1)))
        self.pool: Any = None
        self.per_path = 0.01
        self.failed = 0

    def plan(self, pairs: np.ndarray) -> list[SampledPath | None]:
        """One path per (sx, sy, gx, gy) row; None where plan_path found none."""
        t0 = time.perf_counter()
        bar = _bar(self.progress, len(pairs), "aimed paths", "path")
        results: list[Any] = []
        if self.workers > 1 and self.pool is None and len(pairs) * self.per_path > 4.0:
            import multiprocessing as mp

            self.pool = mp.get_context("spawn").Pool(self.workers, initializer=_aim_init, initargs=(self.fmap,))
        if self.pool is not None:
            size = max(4, min(64, math.ceil(len(pairs) / (self.workers * 8))))
            chunks = [pairs[i : i + size] for i in range(0, len(pairs), size)]
            for r in self.pool.imap(_aim_plan, chunks):
                results.extend(r)
                if bar is not None:
                    bar.update(len(r))
        else:
            _AIM["prm"] = self.prm
            for i in range(0, len(pairs), 16):
                r = _aim_plan(pairs[i : i + 16])
                results.extend(r)
                if bar is not None:
                    bar.update(len(r))
            self.per_path = max(1e-4, (time.perf_counter() - t0) / max(1, len(pairs)))
        if bar is not None:
            bar.close()
        self.failed += sum(r is None for r in results)
        return [None if r is None else SampledPath(*r) for r in results]

    def close(self) -> None:
        if self.pool is not None:
            self.pool.close()
            self.pool.join()
            self.pool = None


def _aimed_pairs(
    grid: SquareGrid, reach: Reachability, targets: np.ndarray, want: np.ndarray, rng: np.random.Generator,
    *, near_m: tuple[float, float],
) -> tuple[np.ndarray, np.ndarray]:
    """(k, 4) start/goal pairs and the target cell of each: goals at known-good points of the
    target cells (``want`` each), starts in reachable cells ``near_m`` metres away (anywhere
    reachable if none is)."""
    from scipy.spatial import cKDTree

    cells = np.flatnonzero(reach.reachable)
    centres = grid.center(cells)
    tree = cKDTree(centres)
    rows = []
    owner: list[int] = []
    lo, hi = near_m
    for c, k in zip(targets, want):
        gp = reach.points[int(c)]
        goals = gp[rng.integers(0, len(gp), int(k))]
        centre = grid.center(int(c))
        near = np.asarray(tree.query_ball_point(centre, hi), dtype=np.int64)
        if len(near):
            d = np.hypot(*(centres[near] - centre).T)
            ring = near[d >= lo]
            near = ring if len(ring) else near
        if len(near) == 0:
            near = np.arange(len(cells))
        for goal, sc in zip(goals, cells[near[rng.integers(0, len(near), int(k))]]):
            sp = reach.points[int(sc)]
            start = sp[rng.integers(0, len(sp))]
            rows.append((start[0], start[1], goal[0], goal[1]))
            owner.append(int(c))
    return np.asarray(rows, float).reshape(-1, 4), np.asarray(owner, np.int64)


def _thin(grid: SquareGrid, cells: np.ndarray, priority: np.ndarray) -> np.ndarray:
    """Mask of ``cells`` kept greedily (highest priority first) so that no two kept cells are
    neighbours (Chebyshev distance 1)."""
    ix, iy = grid.unflat(cells)
    blocked = np.zeros((grid.ny + 2, grid.nx + 2), bool)
    keep = np.zeros(len(cells), bool)
    for i in np.argsort(-priority, kind="stable"):
        x, y = int(ix[i]) + 1, int(iy[i]) + 1
        if blocked[y, x]:
            continue
        keep[i] = True
        blocked[y - 1 : y + 2, x - 1 : x + 2] = True
    return keep


def build_behavioural_map(
    fmap: FloorMap,
    model: Any,
    *,
    paths: PathSet | None = None,
    seed: int = 0,
    workers: int | None = None,
    progress: bool = False,
    cell_m: float | None = None,
    min_samples: int | None = None,
    max_paths: int | None = None,
    max_rounds: int | None = None,
    map_source: str | None = None,
) -> BehaviouralMap:
    """Build the behavioural map of ``fmap`` with classifier ``model`` (see module doc).

    ``paths``: use exactly these paths (no coverage rounds). ``workers``: processes for path
    generation (None = every core when a round is long enough to pay for a process pool).
    """
    from shared.planning.paths import PathError, generate_random_paths, get_prm
    from shared.planning.prm import PRMError
    from shared.settings import get_settings

    cfg = get_settings().bmap
    ds = get_settings().paths.sample_ds_m
    t0 = time.perf_counter()
    mid = model_identity(model)
    min_samples = cfg.min_samples_per_cell if min_samples is None else int(min_samples)
    max_paths = cfg.max_paths if max_paths is None else int(max_paths)
    max_rounds = cfg.max_rounds if max_rounds is None else int(max_rounds)
    grid = SquareGrid.from_map(fmap, cell_m=cell_m)
    prm = get_prm(fmap)
    reach = reachability(grid, prm, min_fraction=cfg.reachable_min_fraction, seed=seed)
    reachable = reach.reachable
    stride = cfg.window_stride
    parts: list[WindowRecords] = []
    counts = np.zeros(grid.n_cells, np.int64)
    rounds: list[dict[str, Any]] = []
    unplannable: list[int] = []
    n_paths = 0
    t_paths = t_cls = 0.0

    def absorb(ps: list[SampledPath], kind: str, seconds: float) -> None:
        nonlocal n_paths, t_cls, t_paths
        tc = time.perf_counter()
        rec = classify_paths(ps, grid, model, stride=stride, progress=progress, counts=counts,
                             cap=cfg.max_windows_per_cell)
        t_cls += time.perf_counter() - tc
        t_paths += seconds
        parts.append(rec)
        n_paths += len(ps)
        rounds.append({"kind": kind, "paths": len(ps), "windows": int(len(rec.cell)),
                       "covered": int(np.sum(counts[reachable] >= min_samples)), "paths_s": round(seconds, 3)})

    planner = _AimedPlanner(fmap, prm, workers, progress)
    try:
        if paths is not None:
            absorb(paths.paths, "given", 0.0)
        else:
            n_reach = int(reachable.sum())
            if n_reach == 0:
                raise BehaviouralMapError(
                    f"map {fmap.name!r}: no cell is reachable by paths (free space too narrow for the roadmap "
                    f"clearance settings.prm.clearance_m = {prm.clearance}?)"
                )
            # round 0: random pairs over the whole floor
            x0, y0, x1, y1 = fmap.bounds
            wpp = max(20.0, 0.5 * math.hypot(x1 - x0, y1 - y0) / ds)  # windows per random path, roughly
            need = math.ceil(2.0 * min_samples * n_reach / wpp)  # twice the coverage target
            rich = math.ceil(float(cfg.mean_windows_per_cell) * n_reach / wpp)
            # small maps get mean_windows_per_cell; large ones at most 200 paths more than `need`
            # (aimed rounds then fill their rooms far more cheaply than long random paths)
            count0 = int(min(max_paths, max(32, need, min(rich, need + 200))))
            places = [p.name for p in fmap.places]
            n_places = min(count0 // 4, 20 * len(places)) if len(places) >= 2 else 0
            n_rand = count0 - n_places
            w0 = workers if workers is not None else (1 if n_rand * 0.004 * wpp / 100 < 3.0 else None)
            # the first round on the roadmap, then again on one of each population clearance
            for r, clr in enumerate([None, *cfg.population_clearances_m]):
                pp = None if clr is None else {"clearance": float(clr)}
                tag = "" if clr is None else f"@{clr:g}m"
                s_rand = seed * 1000 + 100 * r  # places: s_rand + 999 on the roadmap, s_rand + 99 on the others
                s_places = s_rand + (999 if clr is None else 99)
                stage = "random" + tag
                try:
                    ts = time.perf_counter()
                    ps = generate_random_paths(fmap, n_rand, s_rand, workers=w0, progress=progress, prm_params=pp)
                    absorb(ps.paths, stage, time.perf_counter() - ts)
                    if n_places:
                        stage = "places" + tag
                        ts = time.perf_counter()
                        ps = generate_random_paths(fmap, n_places, s_places, areas=places, workers=1,
                                                   progress=progress, prm_params=pp)
                        absorb(ps.paths, stage, time.perf_counter() - ts)
                except (PRMError, PathError) as exc:
                    if clr is None:
                        raise
                    rounds.append({"kind": stage, "paths": 0, "skipped": str(exc)[:200]})
            # aimed rounds: short paths ending in the cells that still miss windows
            near = (1.5 * grid.cell_m, 4.0 * grid.cell_m + 1.0)
            fails = np.zeros(grid.n_cells, np.int64)
            tries = np.zeros(grid.n_cells, np.int64)  # aimed paths planned per target cell
            gains = np.zeros(grid.n_cells, np.int64)  # windows those rounds added to it
            for r in range(1, max_rounds):
                # a cell smooth paths (almost) never end in — aimed paths there keep failing, 3 in 4
                # or more — is not counted as reachable (reported as unplannable)
                dead = reachable & (counts < min_samples) & (fails >= 4) & (fails >= 3 * tries)
                if dead.any():
                    reachable &= ~dead
                    unplannable.extend(int(c) for c in np.flatnonzero(dead))
                deficit = np.where(reachable, np.maximum(0, min_samples - counts), 0)
                todo = np.flatnonzero(deficit > 0)
                if len(todo) == 0 or n_paths >= max_paths:
                    break
                # a path ending in a cell crosses its neighbours: aim at most one cell per 3 × 3 block
                todo = todo[_thin(grid, todo, deficit[todo])]
                # a path ending in a cell leaves ~ (cell side · sqrt(reachable share)) / δs windows there;
                # once a cell has been aimed at, use what its paths really left
                guess = np.maximum(2.0, 0.6 * grid.cell_m * np.sqrt(reach.fraction[todo]) / ds)
                seen = tries[todo] > 0
                per_visit = np.where(seen, np.maximum(0.5, gains[todo] / np.maximum(1, tries[todo])), guess)
                # paths aimed at one cell fill its neighbours too: allow 1, 2, 4, … paths per cell per round
                want = np.clip(np.ceil(deficit[todo] / per_visit).astype(int), 1, min(32, 2 ** (r - 1)))
                budget = max_paths - n_paths
                if want.sum() > budget:
                    want = np.maximum(1, (want * budget) // want.sum())
                    keep = np.cumsum(want) <= budget
                    todo, want = todo[keep], want[keep]
                rng = np.random.default_rng([seed, 1000 + r])
                pairs, owner = _aimed_pairs(grid, reach, todo, want, rng, near_m=near)
                ts = time.perf_counter()
                planned = planner.plan(pairs)
                ok = np.array([p is not None for p in planned], bool)
                np.add.at(fails, owner[~ok], 1)
                np.add.at(tries, owner[ok], 1)
                before = counts[todo].copy()
                absorb([p for p in planned if p is not None], "aimed", time.perf_counter() - ts)
                gains[todo] += counts[todo] - before
    finally:
        planner.close()
    rec = WindowRecords.concat(parts, int(getattr(model, "latent", 5)))
    tc = time.perf_counter()
    modes = cluster_modes(rec, grid.n_cells, merge_rad=cfg.mode_merge_rad, min_windows=cfg.min_mode_windows,
                          min_fraction=cfg.min_mode_fraction)
    t_cluster = time.perf_counter() - tc
    class_counts = np.zeros((grid.n_cells, 3), np.int64)
    if len(rec.cell):
        np.add.at(class_counts, (rec.cell, rec.cls), 1)
    covered = reachable & (counts >= min_samples)
    uncovered = np.flatnonzero(reachable & ~covered)
    rc = counts[reachable]
    coverage = {
        "cells": int(grid.n_cells),
        "valid_cells": int(grid.valid.sum()),
        "reachable_cells": int(reachable.sum()),
        "covered_cells": int(covered.sum()),
        "covered_fraction": float(covered.sum() / max(1, reachable.sum())),
        "min_samples_per_cell": int(min_samples),
        "min_windows_reachable": int(rc.min()) if len(rc) else 0,
        "median_windows_reachable": float(np.median(rc)) if len(rc) else 0.0,
        "uncovered": [[int(a), int(b)] for a, b in zip(*grid.unflat(uncovered[:200]))],
        "paths": int(n_paths),
        "failed_aimed_paths": int(planner.failed),
        "unplannable_cells": [[int(a), int(b)] for a, b in zip(*grid.unflat(np.asarray(unplannable, np.int64)))],
        "windows": int(len(rec.cell)),
        "rounds": rounds,
    }
    meta = {
        "map_name": fmap.name,
        "map_source": map_source or fmap.name,
        "model_name": model_name(model),
        "window_n": int(getattr(model, "n", 12)),
        "window_stride": int(stride),
        "seed": int(seed),
        "settings": cfg.model_dump(),
        "build_s": round(time.perf_counter() - t0, 3),
        "paths_s": round(t_paths, 3),
        "classify_s": round(t_cls, 3),
        "cluster_s": round(t_cluster, 3),
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    return BehaviouralMap(grid=grid, map_hash=fmap.content_hash(), model_id=mid, modes=modes,
                          class_counts=class_counts, reach_fraction=reach.fraction, coverage=coverage, meta=meta)


# ---------------------------------------------------------------------- plotting
CLASS_COLOURS = {"left": "tab:blue", "right": "tab:red", "straight": "tab:green"}


def plot_behavioural_map(bmap: BehaviouralMap, fmap: FloorMap, ax: Any = None, route: Any = None,
                         *, min_prior: float = 0.1) -> Any:
    """Cells coloured by dominant class (shade = its share), an arrow per mode (length ∝ prior)
    like the paper's behavioural-map figure; ``route`` (RouteReference or SampledPath) overlaid
    with its per-cell reference headings in black."""
    import matplotlib.pyplot as plt
    from matplotlib.colors import to_rgba
    from matplotlib.patches import Patch

    from shared.maps.plot import add_polygon_patches, plot_map

    if ax is None:
        _, ax = plt.subplots(figsize=(8, 8))
    plot_map(fmap, ax, labels=True, markers=False, title=f"behavioural map of {fmap.name}")
    g = bmap.grid
    dom = bmap.dominant_class()
    tot = bmap.class_counts.sum(axis=1)
    cells = np.flatnonzero(g.valid & (tot > 0))
    anchor = g.center(np.arange(g.n_cells))
    if len(cells):
        ix, iy = g.unflat(cells)
        x0 = g.origin_x + ix * g.cell_m
        y0 = g.origin_y + iy * g.cell_m
        free_parts = shapely.intersection(shapely.box(x0, y0, x0 + g.cell_m, y0 + g.cell_m), fmap.free_space)
        # arrows start inside each cell's free part
        inside = shapely.contains_xy(free_parts, anchor[cells, 0], anchor[cells, 1])
        rp = shapely.get_coordinates(shapely.point_on_surface(free_parts[~inside]))
        if len(rp) == int((~inside).sum()):
            anchor[cells[~inside]] = rp
        for cell, geom in zip(cells, free_parts):  # each cell's free part: the square minus walls
            share = bmap.class_counts[cell, dom[cell]] / tot[cell]
            colour = to_rgba(CLASS_COLOURS[CLASSES[dom[cell]]], alpha=0.15 + 0.35 * share)
            add_polygon_patches(ax, geom, facecolor=colour, edgecolor=(0, 0, 0, 0.15), linewidth=0.3, zorder=2)
    m = bmap.modes
    # the (up to) three most likely modes of each cell, arrows from the cell centre
    rank = np.arange(bmap.n_modes) - bmap._offsets[m["mode_cell"]] if bmap.n_modes else np.zeros(0, np.int64)
    sel = (m["mode_prior"] >= min_prior) & (rank < 3)
    if sel.any():
        c = anchor[m["mode_cell"][sel]]
        th = m["mode_theta"][sel].astype(float)
        length = 0.48 * g.cell_m * (0.35 + 0.65 * m["mode_prior"][sel])
        colours = [CLASS_COLOURS[CLASSES[k]] for k in m["mode_class"][sel]]
        ax.quiver(c[:, 0], c[:, 1], length * np.cos(th), length * np.sin(th), color=colours, angles="xy",
                  scale_units="xy", scale=1.0, width=0.0025, headwidth=4, headlength=4, zorder=3, pivot="tail")
    if route is not None:
        path = getattr(route, "path", route)
        ax.plot(path.x, path.y, "-", color="black", linewidth=1.5, zorder=4)
        cells = getattr(route, "cells", None)
        if cells:
            on = [cr for cr in cells if cr.distance_cells == 0]
            c = g.center(g.flat(np.array([cr.ix for cr in on]), np.array([cr.iy for cr in on])))
            th = np.array([cr.theta for cr in on])
            ax.quiver(c[:, 0], c[:, 1], 0.4 * np.cos(th), 0.4 * np.sin(th), color="black", angles="xy",
                      scale_units="xy", scale=1.0, width=0.004, zorder=5, pivot="middle")
    handles = [Patch(facecolor=CLASS_COLOURS[k], alpha=0.5, label=k) for k in CLASSES]
    ax.legend(handles=handles, loc="upper right", fontsize=8)
    return ax
