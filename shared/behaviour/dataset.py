"""Window datasets built from sampled paths, with a path-level split.

:func:`build_dataset` cuts every path of a :class:`~shared.planning.sampling.PathSet` into windows
(eq. (3), :func:`shared.behaviour.windows.sliding_windows`), labels them (:mod:`shared.behaviour.labels`),
and assigns each *path* — with all its windows and all its rotated copies — to exactly
one of train / validation / test, stratified by path class. No window of a held-out path
is ever trained on. Optional rotation augmentation turns every path into ``rotation_copies``
copies rotated by angles drawn uniformly in [0, 2π) (seeded), so a classifier trained on the
axis-aligned cross map also sees arbitrary headings (real tracks have any heading, and the
features carry absolute cos θ / sin θ).

A :class:`WindowDataset` is saved as one ``.npz`` with its config, the map hash, the source
path-set meta and a content hash (``dataset_hash``); the same config and path set always
give the same arrays and the same hash.

Also here: analytic paths (straight lines, circular arcs, clothoids) built directly with
numpy, used by the tests and by :func:`synthetic_turn_paths`.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shared.behaviour.labels import AMBIGUOUS, LEFT, RIGHT, STRAIGHT, class_counts, window_labels
from shared.behaviour.windows import CLASSES, FEATURES, sliding_windows
from shared.common.files import save_npz_atomic
from shared.planning.sampling import LABEL_UNKNOWN, PathSet, SampledPath

TRAIN, VAL, TEST = 0, 1, 2
SPLITS = ("train", "val", "test")
DATASET_VERSION = 1


class DatasetError(ValueError):
    """A dataset cannot be built, or a dataset file is missing / malformed."""


# ---------------------------------------------------------------------------- analytic paths
def clothoid_path(
    segments: list[tuple[float, float, float]],
    ds: float = 0.1,
    x0: float = 0.0,
    y0: float = 0.0,
    theta0: float = 0.0,
    oversample: int = 20,
) -> SampledPath:
    """A G2 path whose curvature is piecewise linear in s, sampled every ``ds``.

    ``segments`` = [(length_m, kappa_start, kappa_end), ...]: (L, 0, 0) is a straight line,
    (L, k, k) a circular arc (k > 0 turns left), (L, k0, k1) a clothoid. θ is integrated
    exactly, x and y with the trapezoidal rule on an ``oversample``× finer grid.
    """
    if not segments:
        raise DatasetError("clothoid_path needs at least one segment")
    if ds <= 0:
        raise DatasetError(f"ds must be > 0, got {ds}")
    total = float(sum(seg[0] for seg in segments))
    if total <= 0:
        raise DatasetError("clothoid_path: total length must be > 0")
    h = ds / oversample
    m = int(np.floor(total / h + 1e-9))
    sf = np.arange(m + 1) * h
    kap = np.empty_like(sf)
    th = np.empty_like(sf)
    s_start, th_start = 0.0, theta0
    for i, (length, k0, k1) in enumerate(segments):
        s_end = s_start + length
        last = i == len(segments) - 1
        sel = (sf >= s_start) & ((sf <= s_end) if last else (sf < s_end))
        u = sf[sel] - s_start
        rate = (k1 - k0) / length if length > 0 else 0.0
        kap[sel] = k0 + rate * u
        th[sel] = th_start + k0 * u + 0.5 * rate * u**2
        th_start += k0 * length + 0.5 * (k1 - k0) * length
        s_start = s_end
    c, s_ = np.cos(th), np.sin(th)
    xf = x0 + np.concatenate([[0.0], np.cumsum(0.5 * (c[1:] + c[:-1]) * h)])
    yf = y0 + np.concatenate([[0.0], np.cumsum(0.5 * (s_[1:] + s_[:-1]) * h)])
    idx = np.arange(0, m + 1, oversample)
    return SampledPath(s=sf[idx].copy(), x=xf[idx], y=yf[idx], theta=th[idx], kappa=kap[idx])


def straight_path(length: float, ds: float = 0.1, theta0: float = 0.0) -> SampledPath:
    return clothoid_path([(length, 0.0, 0.0)], ds=ds, theta0=theta0)


def arc_path(length: float, kappa: float, ds: float = 0.1, theta0: float = 0.0) -> SampledPath:
    return clothoid_path([(length, kappa, kappa)], ds=ds, theta0=theta0)


def turn_path(
    angle: float,
    radius: float,
    transition: float = 1.0,
    approach: float = 3.0,
    exit_: float = 3.0,
    ds: float = 0.1,
    theta0: float = 0.0,
) -> SampledPath:
    """Straight – clothoid – arc – clothoid – straight; ``angle`` > 0 turns left."""
    k = np.sign(angle) / radius
    turn_in_clothoids = k * transition  # heading change of both transition clothoids together
    arc_len = max((abs(angle) - abs(turn_in_clothoids)) / abs(k), 0.0) if angle != 0 else 0.0
    segs = [(approach, 0.0, 0.0), (transition, 0.0, k)]
    if arc_len > 0:
        segs.append((arc_len, k, k))
    segs += [(transition, k, 0.0), (exit_, 0.0, 0.0)]
    return clothoid_path(segs, ds=ds, theta0=theta0)


def synthetic_turn_paths(count: int, seed: int = 0, ds: float = 0.1) -> PathSet:
    """Class-balanced analytic paths (no map): left / right turns of 45–120° with radii 1.5–4 m,
    and straight paths with a gentle lateral S-shift. Labels index CLASSES."""
    rng = np.random.default_rng(seed)
    paths: list[SampledPath] = []
    labels: list[int] = []
    for i in range(count):
        cls = i % 3
        theta0 = float(rng.uniform(-np.pi, np.pi))
        approach, exit_ = rng.uniform(2.0, 5.0, size=2)
        if cls == STRAIGHT:
            k = float(rng.uniform(0.0, 0.04)) * rng.choice([-1, 1])
            segs = [(approach, 0.0, 0.0), (2.0, 0.0, k), (2.0, k, -k), (2.0, -k, 0.0), (exit_, 0.0, 0.0)]
            p = clothoid_path(segs, ds=ds, theta0=theta0)
        else:
            angle = float(rng.uniform(np.pi / 4, 2 * np.pi / 3)) * (1 if cls == LEFT else -1)
            p = turn_path(angle, float(rng.uniform(1.5, 4.0)), float(rng.uniform(0.5, 1.5)), approach, exit_, ds, theta0)
        paths.append(p)
        labels.append(cls)
    return PathSet(paths, np.array(labels), meta={"generator": "synthetic_turn_paths", "seed": seed, "count": count})


def rotate_path(p: SampledPath, phi: float) -> SampledPath:
    """The path rotated by ``phi`` about the origin (θ shifted by ``phi``, κ unchanged)."""
    c, s = np.cos(phi), np.sin(phi)
    return SampledPath(s=p.s, x=c * p.x - s * p.y, y=s * p.x + c * p.y, theta=p.theta + phi, kappa=p.kappa)


# ---------------------------------------------------------------------------- config + dataset
@dataclass(frozen=True)
class DatasetConfig:
    label_protocol: str = "geometric"
    n: int = 12
    stride: int = 1
    turn_threshold_rad: float = 0.12
    straight_threshold_rad: float = 0.06
    split: tuple[float, float, float] = (0.7, 0.15, 0.15)
    split_seed: int = 0
    rotation: str = "none"  # "none" | "random"
    rotation_copies: int = 1
    rotation_seed: int = 0
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.label_protocol not in ("geometric", "paper"):
            raise DatasetError(f"unknown label protocol {self.label_protocol!r} (geometric | paper)")
        if self.rotation not in ("none", "random"):
            raise DatasetError(f"unknown rotation augmentation {self.rotation!r} (none | random)")
        if len(self.split) != 3 or any(f < 0 for f in self.split) or abs(sum(self.split) - 1) > 1e-6:
            raise DatasetError(f"split fractions must be 3 non-negative numbers summing to 1, got {self.split}")
        if self.rotation_copies < 1:
            raise DatasetError("rotation_copies must be ≥ 1")

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["split"] = list(self.split)
        return d

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> DatasetConfig:
        d = dict(d)
        d["split"] = tuple(d["split"])
        return cls(**d)

    @classmethod
    def from_settings(cls, **overrides: Any) -> DatasetConfig:
        from shared.settings import get_settings

        w = get_settings().windows
        base: dict[str, Any] = dict(
            label_protocol=w.label_protocol,
            n=w.n,
            stride=w.stride,
            turn_threshold_rad=w.turn_threshold_rad,
            straight_threshold_rad=w.straight_threshold_rad,
        )
        base.update(overrides)
        return cls(**base)


@dataclass
class WindowDataset:
    windows: np.ndarray  # (N, 5, n) float32
    labels: np.ndarray  # (N,) int64, AMBIGUOUS = -1 under the geometric protocol
    path_index: np.ndarray  # (N,) int64, index into the source path set
    split: np.ndarray  # (N,) int8: TRAIN / VAL / TEST
    path_split: np.ndarray  # (P,) int8: the split of every source path
    config: DatasetConfig
    meta: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.labels)

    @property
    def dataset_hash(self) -> str:
        h = hashlib.sha256()
        for a in (self.windows, self.labels, self.path_index, self.split):
            h.update(np.ascontiguousarray(a).tobytes())
        h.update(json.dumps(self.config.to_json(), sort_keys=True).encode())
        h.update(str(self.meta.get("map_hash")).encode())
        return h.hexdigest()

    def indices(self, split: int, labelled: bool = True, balanced: bool = False, seed: int = 0) -> np.ndarray:
        """Window indices of ``split``; ``labelled`` drops AMBIGUOUS; ``balanced`` undersamples every
        class to the rarest one's count (seeded)."""
        sel = self.split == split
        if labelled:
            sel &= self.labels != AMBIGUOUS
        idx = np.flatnonzero(sel)
        if not balanced:
            return idx
        rng = np.random.default_rng(seed)
        per = [idx[self.labels[idx] == c] for c in range(len(CLASSES))]
        m = min(len(p) for p in per)
        if m == 0:
            raise DatasetError(
                f"cannot balance the {SPLITS[split]} split: class counts "
                f"{ {c: len(p) for c, p in zip(CLASSES, per, strict=False)} }"
            )
        out = np.concatenate([np.sort(rng.choice(p, m, replace=False)) for p in per])
        return np.sort(out)

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = {"windows": len(self), "paths": int(len(self.path_split)), "dataset_hash": self.dataset_hash}
        for i, name in enumerate(SPLITS):
            sel = self.split == i
            out[name] = {"paths": int(np.sum(self.path_split == i)), **class_counts(self.labels[sel])}
        return out

    # ------------------------------------------------------------------ storage
    def save(self, path: str | Path) -> None:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        info = {
            "version": DATASET_VERSION,
            "config": self.config.to_json(),
            "meta": self.meta,
            "dataset_hash": self.dataset_hash,
            "features": list(FEATURES),
            "classes": list(CLASSES),
        }
        save_npz_atomic(
            p,
            windows=self.windows,
            labels=self.labels,
            path_index=self.path_index,
            split=self.split,
            path_split=self.path_split,
            info=np.frombuffer(json.dumps(info, sort_keys=True).encode(), dtype=np.uint8),
        )

    @classmethod
    def load(cls, path: str | Path) -> WindowDataset:
        p = Path(path)
        if not p.is_file():
            raise DatasetError(f"dataset {p} does not exist")
        try:
            with np.load(p, allow_pickle=False) as z:
                info = json.loads(bytes(z["info"]).decode())
                arrays = {k: z[k] for k in ("windows", "labels", "path_index", "split", "path_split")}
        except Exception as exc:  # noqa: BLE001
            raise DatasetError(f"dataset {p}: unreadable ({exc})") from exc
        if info.get("version") != DATASET_VERSION:
            raise DatasetError(f"dataset {p}: version {info.get('version')}, expected {DATASET_VERSION}")
        ds = cls(config=DatasetConfig.from_json(info["config"]), meta=info["meta"], **arrays)
        if ds.dataset_hash != info["dataset_hash"]:
            raise DatasetError(f"dataset {p}: content hash mismatch (file corrupted or edited)")
        return ds


def split_paths(labels: np.ndarray, fractions: tuple[float, float, float], seed: int) -> np.ndarray:
    """Path-level split, stratified by path label: (P,) int8 of TRAIN / VAL / TEST."""
    labels = np.asarray(labels)
    out = np.zeros(len(labels), dtype=np.int8)
    rng = np.random.default_rng(seed)
    for lab in np.unique(labels):
        idx = np.flatnonzero(labels == lab)
        idx = idx[rng.permutation(len(idx))]
        n_tr = int(round(fractions[0] * len(idx)))
        n_va = int(round(fractions[1] * len(idx)))
        out[idx[n_tr : n_tr + n_va]] = VAL
        out[idx[n_tr + n_va :]] = TEST
    return out


def path_windows(p: SampledPath, cfg: DatasetConfig, path_label: int) -> tuple[np.ndarray, np.ndarray]:
    w = sliding_windows(p.x, p.y, p.theta, p.kappa, n=cfg.n, stride=cfg.stride)
    if len(w) == 0:
        return w, np.zeros(0, dtype=np.int64)
    lab = window_labels(w, cfg.label_protocol, path_label, cfg.turn_threshold_rad, cfg.straight_threshold_rad)
    return w, lab


def build_dataset(paths: PathSet, cfg: DatasetConfig, map_hash: str | None = None) -> WindowDataset:
    """Windows of every path (and rotated copies), labelled, with a stratified path-level split."""
    if len(paths) == 0:
        raise DatasetError("the path set is empty")
    if cfg.label_protocol == "paper" and np.any(paths.labels == LABEL_UNKNOWN):
        raise DatasetError("the paper label protocol needs class-labelled paths (e.g. the cross protocol)")
    path_split = split_paths(paths.labels, cfg.split, cfg.split_seed)
    rng = np.random.default_rng(cfg.rotation_seed)
    chunks_w, chunks_l, chunks_p = [], [], []
    for i, (p, lab) in enumerate(zip(paths.paths, paths.labels, strict=False)):
        copies = [p]
        if cfg.rotation == "random":
            phis = rng.uniform(0.0, 2 * np.pi, size=cfg.rotation_copies)
            copies = [rotate_path(p, float(phi)) for phi in phis]
        for q in copies:
            w, wl = path_windows(q, cfg, int(lab))
            if len(w):
                chunks_w.append(w)
                chunks_l.append(wl)
                chunks_p.append(np.full(len(w), i, dtype=np.int64))
    if not chunks_w:
        raise DatasetError(f"no path is long enough for a window of n={cfg.n} samples")
    path_index = np.concatenate(chunks_p)
    meta = {
        "map_hash": map_hash if map_hash is not None else paths.meta.get("map_hash"),
        "paths_meta": paths.meta,
        "path_counts": {c: int(np.sum(paths.labels == k)) for k, c in enumerate(CLASSES)},
    }
    return WindowDataset(
        windows=np.concatenate(chunks_w).astype(np.float32),
        labels=np.concatenate(chunks_l),
        path_index=path_index,
        split=path_split[path_index],
        path_split=path_split,
        config=cfg,
        meta=meta,
    )


__all__ = [
    "AMBIGUOUS",
    "DatasetConfig",
    "DatasetError",
    "LEFT",
    "RIGHT",
    "SPLITS",
    "STRAIGHT",
    "TEST",
    "TRAIN",
    "VAL",
    "WindowDataset",
    "arc_path",
    "build_dataset",
    "clothoid_path",
    "rotate_path",
    "split_paths",
    "straight_path",
    "synthetic_turn_paths",
    "turn_path",
]
