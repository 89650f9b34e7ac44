"""Map model: the free space of one floor, in metres.

A :class:`FloorMap` is immutable and hashable; :meth:`FloorMap.content_hash` is the
sha256 of its canonical JSON and ties behavioural maps and models to the map they were
built from. Importers and the exporter live in :mod:`shared.map_io`.

Geometry conventions: x right, y up, metres; θ in radians, 0 = +x, counter-clockwise.
Free space = outer boundary (explicit, or the bounding box of every vertex when a file
has none) minus the union of obstacle polygons. Danger zones (e.g. stairways) are
areas inside the floor where guidance never disengages; places are named destinations;
markers are floor ArUco markers used by the localiser.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Polygon
from shapely.ops import unary_union

Ring = tuple[tuple[float, float], ...]


class MapError(ValueError):
    """A map is invalid or cannot be read. The message names file, line and reason."""

    def __init__(self, reason: str, *, file: str | None = None, line: int | None = None) -> None:
        self.reason = reason
        self.file = file
        self.line = line
        where = ""
        if file is not None:
            where = f"{file}"
            if line is not None:
                where += f":{line}"
            where += ": "
        super().__init__(f"{where}{reason}")


@dataclass(frozen=True)
class Place:
    name: str
    x: float
    y: float


@dataclass(frozen=True)
class Marker:
    id: int
    x: float
    y: float
    theta: float


@dataclass(frozen=True)
class DangerZone:
    name: str
    ring: Ring


@dataclass(frozen=True, eq=True)
class FloorMap:
    """Immutable floor map. Construct through importers, or directly with validated rings."""

    name: str
    boundary: Ring
    obstacles: tuple[Ring, ...] = ()
    danger_zones: tuple[DangerZone, ...] = ()
    places: tuple[Place, ...] = ()
    markers: tuple[Marker, ...] = ()
    boundary_explicit: bool = False
    meta: tuple[tuple[str, str], ...] = field(default=())

    # ------------------------------------------------------------------ identity
    def canonical(self) -> dict[str, Any]:
        """Canonical JSON-able content (the name is not part of the content)."""

        def r(ring: Ring) -> list[list[float]]:
            return [[round(float(x), 9), round(float(y), 9)] for x, y in ring]

        return {
            "boundary": r(self.boundary),
            "boundary_explicit": self.boundary_explicit,
            "obstacles": [r(o) for o in self.obstacles],
            "danger_zones": [{"name": d.name, "ring": r(d.ring)} for d in self.danger_zones],
            "places": [{"name": p.name, "x": round(p.x, 9), "y": round(p.y, 9)} for p in self.places],
            "markers": [
                {"id": m.id, "x": round(m.x, 9), "y": round(m.y, 9), "theta": round(m.theta, 9)}
                for m in self.markers
            ],
        }

    @cached_property
    def _hash(self) -> str:
        blob = json.dumps(self.canonical(), sort_keys=True, separators=(",", ":")).encode()
        return hashlib.sha256(blob).hexdigest()

    def content_hash(self) -> str:
        return self._hash

    def __hash__(self) -> int:
        return hash(self._hash)

    # ------------------------------------------------------------------ geometry
    @cached_property
    def boundary_polygon(self) -> Polygon:
        return Polygon(self.boundary)

    @cached_property
    def obstacle_union(self) -> Polygon | MultiPolygon:
        if not self.obstacles:
            return Polygon()
        return unary_union([Polygon(o).buffer(0) for o in self.obstacles])

    @cached_property
    def free_space(self) -> Polygon | MultiPolygon:
        free = self.boundary_polygon.difference(self.obstacle_union)
        shapely.prepare(free)
        return free

    def inflated_free_space(self, clearance: float) -> Polygon | MultiPolygon:
        """Free space shrunk by ``clearance`` metres (walls and obstacles inflated)."""
        if clearance <= 0:
            return self.free_space
        g = self.free_space.buffer(-clearance, join_style="mitre")
        shapely.prepare(g)
        return g

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        return tuple(self.boundary_polygon.bounds)  # type: ignore[return-value]

    @property
    def free_area(self) -> float:
        return float(self.free_space.area)

    def contains(self, x: Any, y: Any) -> np.ndarray:
        """Vectorised point-in-free-space test."""
        return shapely.contains_xy(self.free_space, np.asarray(x, float), np.asarray(y, float))

    def in_danger_zone(self, x: float, y: float) -> bool:
        return any(Polygon(d.ring).covers(shapely.Point(x, y)) for d in self.danger_zones)

    def place(self, name: str) -> Place:
        for p in self.places:
            if p.name == name:
                return p
        known = ", ".join(p.name for p in self.places) or "none"
        raise MapError(f"unknown place {name!r} on map {self.name!r} (known: {known})")

    def marker(self, marker_id: int) -> Marker | None:
        for m in self.markers:
            if m.id == marker_id:
                return m
        return None


BUNDLED = ("cross", "povo2Atrium")


def bundled_map_path(name: str) -> Path:
    """Path of a map bundled inside the package (``cross``, ``povo2Atrium``)."""
    ref = resources.files("shared") / "data" / "maps" / f"{name}.txt"
    return Path(str(ref))


def load_map(name_or_path: str | Path) -> FloorMap:
    """Load a bundled map by name, or any supported file by path (see shared.map_io)."""
    from shared import map_io

    p = Path(name_or_path)
    if not p.exists() and str(name_or_path) in BUNDLED:
        return map_io.load_bundled(str(name_or_path))
    if not p.exists():
        raise MapError(
            f"no map file {str(name_or_path)!r}; give a path or one of the bundled maps: {', '.join(BUNDLED)}"
        )
    return map_io.read_map(p)
