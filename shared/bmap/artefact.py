"""The behavioural-map artefact: :class:`BehaviouralMap`, its file, and the model identity it is tied to.

Artefact (:meth:`BehaviouralMap.save` / :meth:`BehaviouralMap.load`): one compressed
``.npz`` with the grid's free fractions, per-cell class counts and the mode table, plus a
JSON header (format name, version, grid geometry, coverage, map hash, model id, build
parameters). No windows are stored. ``load`` refuses another format version, and — when
given — a different map or model, with a message saying what to rebuild. ``bmap_id`` is the
sha256 of the content (grid, modes, counts, map hash, model id), not of the file.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shared.behaviour.windows import CLASSES
from shared.bmap.grid import SquareGrid, grid_from_json
from shared.bmap.modes import MODE_FIELDS, Mode
from shared.common.files import NpzError, load_npz, save_npz_atomic
from shared.maps.model import FloorMap

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "BehaviouralMap",
    "BehaviouralMapError",
    "default_bmap_path",
    "model_identity",
    "model_name",
]

FORMAT = "humanav.behavioural_map"
FORMAT_VERSION = 1


class BehaviouralMapError(ValueError):
    """A behavioural map cannot be built, read, or used with the given map / model."""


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


@dataclass(eq=False)
class BehaviouralMap:
    """Grid + per-cell behaviour modes, tied to one map (hash) and one model (id)."""

    grid: SquareGrid
    map_hash: str
    model_id: str
    modes: dict[str, np.ndarray]  # struct of arrays, see MODE_FIELDS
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
            for k in MODE_FIELDS:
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
        save_npz_atomic(
            p,
            header=np.frombuffer(json.dumps(header, sort_keys=True).encode(), dtype=np.uint8),
            free_fraction=self.grid.free_fraction.astype(np.float32),
            reach_fraction=self.reach_fraction.astype(np.float32),
            class_counts=self.class_counts.astype(np.int32),
            **self.modes,
        )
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
            arrays = load_npz(p)
            header = json.loads(bytes(arrays.pop("header")).decode())
        except NpzError as exc:
            raise BehaviouralMapError(f"behavioural map {p}: unreadable ({exc.reason})") from None
        except (KeyError, ValueError) as exc:  # no header, or not JSON
            raise BehaviouralMapError(f"behavioural map {p}: unreadable (bad header: {exc})") from None
        if not isinstance(header, dict):
            raise BehaviouralMapError(f"behavioural map {p}: unreadable (the header is not a JSON object)")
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
            modes = {k: arrays[k] for k in MODE_FIELDS}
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
