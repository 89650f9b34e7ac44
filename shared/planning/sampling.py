"""Arc-length sampled paths and path sets (the data exchanged by the offline blocks).

A :class:`SampledPath` holds arrays s, x, y, θ (continuous, unwrapped), κ at a fixed
arc-length step δs. A :class:`PathSet` is a list of them plus one integer label per path
(:data:`LABEL_UNKNOWN`, or an index into :data:`CLASSES`) and a JSON-able
``meta`` dict (generator config, seed, map hash). It is stored as one ``.npz``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shared.common.files import save_npz_atomic

LABEL_UNKNOWN = -1
#: the behaviour classes, in label order: a path's label indexes this (``shared.behaviour.windows`` uses the same tuple)
CLASSES: tuple[str, ...] = ("left", "right", "straight")
FORMAT_VERSION = 1


class PathSetError(ValueError):
    """A path-set file is missing, malformed or of an unknown version."""


@dataclass(frozen=True)
class SampledPath:
    s: np.ndarray
    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    kappa: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.s)
        for name in ("x", "y", "theta", "kappa"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"SampledPath: {name} has {len(getattr(self, name))} samples, s has {n}")

    def __len__(self) -> int:
        return len(self.s)

    @property
    def length(self) -> float:
        return float(self.s[-1] - self.s[0]) if len(self.s) else 0.0

    def xy(self) -> np.ndarray:
        return np.column_stack([self.x, self.y])


@dataclass
class PathSet:
    paths: list[SampledPath]
    labels: np.ndarray  # int64, one per path
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.labels = np.asarray(self.labels, dtype=np.int64)
        if len(self.labels) != len(self.paths):
            raise ValueError(f"PathSet: {len(self.labels)} labels for {len(self.paths)} paths")

    def __len__(self) -> int:
        return len(self.paths)

    def save(self, path: str | Path) -> None:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        lengths = np.array([len(sp) for sp in self.paths], dtype=np.int64)
        cat = (
            (lambda name: np.concatenate([getattr(sp, name) for sp in self.paths]))
            if self.paths
            else (lambda name: np.zeros(0))
        )
        save_npz_atomic(
            p,
            version=np.int64(FORMAT_VERSION),
            lengths=lengths,
            labels=self.labels,
            s=cat("s"),
            x=cat("x"),
            y=cat("y"),
            theta=cat("theta"),
            kappa=cat("kappa"),
            meta=np.frombuffer(json.dumps(self.meta, sort_keys=True).encode(), dtype=np.uint8),
        )

    @classmethod
    def load(cls, path: str | Path) -> PathSet:
        p = Path(path)
        if not p.is_file():
            raise PathSetError(f"path set {p} does not exist")
        try:
            with np.load(p, allow_pickle=False) as z:
                version = int(z["version"])
                if version != FORMAT_VERSION:
                    raise PathSetError(f"path set {p}: format version {version}, expected {FORMAT_VERSION}")
                lengths = z["lengths"]
                arrays = {k: z[k] for k in ("s", "x", "y", "theta", "kappa")}
                labels = z["labels"]
                meta = json.loads(bytes(z["meta"]).decode())
        except PathSetError:
            raise
        except Exception as exc:  # noqa: BLE001
            raise PathSetError(f"path set {p}: unreadable ({exc})") from exc
        offsets = np.concatenate([[0], np.cumsum(lengths)])
        paths = [
            SampledPath(**{k: v[offsets[i] : offsets[i + 1]].copy() for k, v in arrays.items()})
            for i in range(len(lengths))
        ]
        return cls(paths=paths, labels=labels, meta=meta)
