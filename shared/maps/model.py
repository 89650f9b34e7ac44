"""Map model: the free space of one floor, in metres.

A :class:`FloorMap` is immutable and hashable; :meth:`FloorMap.content_hash` is the
sha256 of its canonical JSON and ties behavioural maps and models to the map they were
built from. This module imports no file format: the importers and the exporter are one module
per format (:mod:`shared.maps.polygon_text`, :mod:`shared.maps.geojson`, :mod:`shared.maps.ros`,
:mod:`shared.maps.sidecars`), and :mod:`shared.maps.loading` reads any of them by path or bundled name.

Geometry conventions: x right, y up, metres; θ in radians, 0 = +x, counter-clockwise.
Free space = outer boundary minus the union of obstacle polygons. The boundary is explicit
(GeoJSON ``wall``, ROS image extent) or derived by the importer when a file has none (the
outline of the largest connected walking area inside the bounding box or enclosing wall:
see :mod:`shared.maps.boundary`). Danger zones (e.g. stairways) are
areas inside the floor where guidance never disengages; places are named destinations;
markers are floor ArUco markers used by the localiser.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
import shapely
from shapely.errors import GEOSException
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
        elif line is not None:
            where = f"line {line}: "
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


@dataclass(frozen=True)
class ImportReport:
    """What an importer repaired while reading a map (never part of the map's content or hash).

    Real exports (CAD, MATLAB) close rings only to within rounding and repeat vertices. A ring whose
    last vertex lies within ``tolerance_m`` (``settings.maps.ring_closure_tolerance_m``) of its first
    is closed exactly (``rings_closed``, the largest such gap in ``max_closure_gap_m``); consecutive
    vertices that close together are merged into the first of them (``duplicate_vertices``: zero-length
    and shorter edges, a closing vertex repeated twice). ``rings_dropped``: generated rings thrown
    away (slivers of a ROS occupancy map). ``notes``: where, for the first few repairs.
    """

    source_format: str  # polygon-text, geojson, ros-map
    rings: int = 0  # rings read (obstacles, wall, danger zones)
    rings_closed: int = 0  # ends within tolerance_m, closed exactly
    max_closure_gap_m: float = 0.0
    duplicate_vertices: int = 0  # consecutive vertices within tolerance_m merged
    rings_dropped: int = 0
    tolerance_m: float | None = None  # None: rings are generated, not read (ROS)
    notes: tuple[str, ...] = ()

    MAX_NOTES = 20

    @property
    def repaired(self) -> bool:
        return bool(self.rings_closed or self.duplicate_vertices)

    def merged(self, other: ImportReport) -> ImportReport:
        """This report plus the repairs of ``other`` (e.g. a sidecar's danger zones)."""
        return ImportReport(
            source_format=self.source_format,
            rings=self.rings + other.rings,
            rings_closed=self.rings_closed + other.rings_closed,
            max_closure_gap_m=max(self.max_closure_gap_m, other.max_closure_gap_m),
            duplicate_vertices=self.duplicate_vertices + other.duplicate_vertices,
            rings_dropped=self.rings_dropped + other.rings_dropped,
            tolerance_m=self.tolerance_m if self.tolerance_m is not None else other.tolerance_m,
            notes=(self.notes + other.notes)[: self.MAX_NOTES],
        )

    def as_dict(self) -> dict[str, Any]:
        return {
            "source_format": self.source_format, "rings": self.rings, "rings_closed": self.rings_closed,
            "max_closure_gap_m": self.max_closure_gap_m, "duplicate_vertices": self.duplicate_vertices,
            "rings_dropped": self.rings_dropped, "tolerance_m": self.tolerance_m, "notes": list(self.notes),
        }  # fmt: skip

    def summary(self) -> str:
        """One line for people: what was read and what was repaired."""
        parts = [f"{self.rings} rings read ({self.source_format})"]
        if self.tolerance_m is not None:
            parts.append(
                f"{self.rings_closed} closed within {self.tolerance_m:g} m"
                + (f" (largest gap {self.max_closure_gap_m:.3g} m)" if self.rings_closed else "")
            )
            parts.append(f"{self.duplicate_vertices} duplicate vertices merged")
        if self.rings_dropped:
            parts.append(f"{self.rings_dropped} slivers dropped")
        return "; ".join(parts)


@dataclass(frozen=True, eq=True)
class FloorMap:
    """Immutable floor map. Construct through importers, or directly with validated rings.

    ``import_report`` says what the importer repaired; it is not content: equality, ``hash`` and
    :meth:`content_hash` ignore it, and :func:`dataclasses.replace` carries it over.
    """

    name: str
    boundary: Ring
    obstacles: tuple[Ring, ...] = ()
    danger_zones: tuple[DangerZone, ...] = ()
    places: tuple[Place, ...] = ()
    markers: tuple[Marker, ...] = ()
    boundary_explicit: bool = False
    meta: tuple[tuple[str, str], ...] = field(default=())
    import_report: ImportReport | None = field(default=None, compare=False)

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
        return union_disjoint_groups([ring_polygon(o) for o in self.obstacles])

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

    def position_problem(self, x: float, y: float) -> str | None:
        """Why a walker cannot stand at (x, y): outside the map, inside an obstacle, or in no free space
        (e.g. an enclosed area); None when (x, y) is in the free space."""
        if bool(self.contains(x, y)):
            return None
        x0, y0, x1, y1 = self.bounds
        if not (x0 < x < x1 and y0 < y < y1):
            return f"({x:g}, {y:g}) is outside map {self.name!r} (bounds {x0:g}…{x1:g} × {y0:g}…{y1:g} m)"
        pt = shapely.Point(x, y)
        if not self.boundary_polygon.covers(pt) or (not self.obstacle_union.is_empty and self.obstacle_union.covers(pt)):
            return f"({x:g}, {y:g}) is inside an obstacle or wall of map {self.name!r}"
        return f"({x:g}, {y:g}) is not in the free space of map {self.name!r} (on a wall's edge?)"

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

    def validate(self, *, file: str | None = None) -> FloorMap:
        """Check the whole map (see :func:`validate_map`); returns ``self`` or raises MapError."""
        return validate_map(self, file=file)


# ---------------------------------------------------------------------- validation
def _shoelace(ring: np.ndarray) -> float:
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * float(np.dot(x[:-1], y[1:]) - np.dot(x[1:], y[:-1]))


def ring_polygon(ring: Ring) -> Polygon | MultiPolygon:
    """The area enclosed by a ring, repaired when it self-touches (keyhole slits, spikes)."""
    poly = Polygon(ring)
    if poly.is_valid:
        return poly
    fixed = shapely.make_valid(poly)
    parts = [g for g in shapely.get_parts(fixed) if g.geom_type == "Polygon" and not g.is_empty]
    if not parts:
        return Polygon()
    return parts[0] if len(parts) == 1 else unary_union(parts)


def union_disjoint_groups(polys: list[Any]) -> Polygon | MultiPolygon:
    """``unary_union(polys)``, but only polygons that touch or overlap are unioned together.

    Same point set as unary_union; much faster for many small separate obstacles (speckle of
    an occupancy grid), where a cascaded union of everything is needlessly slow.
    """
    polys = [p for p in polys if not p.is_empty]
    if len(polys) < 64:
        return unary_union(polys) if polys else Polygon()
    arr = np.array(polys, dtype=object)
    left, right = shapely.STRtree(arr).query(arr, predicate="intersects")
    parent = np.arange(len(arr))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for a, b in zip(left.tolist(), right.tolist(), strict=False):
        if a != b:
            ra, rb = find(a), find(b)
            if ra != rb:
                parent[max(ra, rb)] = min(ra, rb)
    label = np.array([find(i) for i in range(len(arr))])
    order = np.argsort(label, kind="stable")
    cuts = np.flatnonzero(np.diff(label[order])) + 1
    parts: list[Any] = []
    for group in np.split(order, cuts):
        if len(group) == 1:
            parts.append(arr[group[0]])
        else:
            parts.extend(shapely.get_parts(unary_union(list(arr[group]))))
    flat = shapely.get_parts(np.array(parts, dtype=object))
    keep = (shapely.get_type_id(flat) == 3) & ~shapely.is_empty(flat)  # 3 = Polygon
    polygons = list(flat[keep])
    return MultiPolygon(polygons) if len(polygons) != 1 else polygons[0]


def rings_needing_full_check(rings: tuple[Ring, ...]) -> list[int]:
    """Indexes of rings that a vectorised pre-check cannot pass (they get validate_ring)."""
    if len(rings) < 64:
        return list(range(len(rings)))
    suspect: list[int] = []
    good: list[int] = []
    for i, r in enumerate(rings):
        if len(r) < 4 or r[0] != r[-1] or len(set(r)) < 3:
            suspect.append(i)
        else:
            good.append(i)
    if good:
        try:
            flat = np.array([xy for i in good for xy in rings[i]], dtype=float)
            idx = np.repeat(np.arange(len(good)), [len(rings[i]) for i in good])
            finite = np.isfinite(flat).all(axis=1)
            ring_finite = np.bincount(idx, weights=~finite, minlength=len(good)) == 0
            flat[~finite] = 0.0
            polys = shapely.polygons(shapely.linearrings(flat, indices=idx))
            ok = shapely.is_valid(polys) & (shapely.area(polys) > 0) & ring_finite
        except Exception:  # noqa: BLE001 - anything odd gets the detailed check
            return list(range(len(rings)))
        suspect.extend(i for i, o in zip(good, ok, strict=False) if not o)
    return sorted(suspect)


def validate_ring(
    points: Any,
    *,
    what: str = "polygon",
    file: str | None = None,
    line: int | None = None,
    allow_self_touch: bool = True,
) -> Ring:
    """Check one closed ring and return it as a tuple of float pairs.

    Rejected (MapError): fewer than 4 vertices, NaN/inf, not closed (last vertex must repeat
    the first), fewer than 3 distinct corners, zero area, edges that cross. With
    ``allow_self_touch`` a ring that only touches itself — the zero-width "keyhole" slit of a
    wall polygon, or a zero-width spike — is accepted: its repaired area must equal its
    signed (shoelace) area, which fails as soon as two edges really cross.
    """
    try:
        arr = np.asarray(points, dtype=float)
    except (TypeError, ValueError) as exc:
        raise MapError(f"{what}: vertices are not numeric pairs ({exc})", file=file, line=line) from None
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise MapError(f"{what}: vertices must be (x, y) pairs", file=file, line=line)
    n = len(arr)
    if n < 4:
        raise MapError(
            f"{what}: a closed ring needs at least 4 vertices (3 corners + the repeated first), got {n}",
            file=file,
            line=line,
        )
    if not np.isfinite(arr).all():
        raise MapError(f"{what}: coordinates must be finite (found NaN or inf)", file=file, line=line)
    if not np.array_equal(arr[0], arr[-1]):
        gap = math.hypot(*(arr[-1] - arr[0]))
        raise MapError(
            f"{what}: ring is not closed: its last vertex ({float(arr[-1, 0])!r}, {float(arr[-1, 1])!r}) is "
            f"{gap:.6g} m from its first ({float(arr[0, 0])!r}, {float(arr[0, 1])!r}); repeat the first vertex "
            "at the end",
            file=file,
            line=line,
        )
    if len(np.unique(arr[:-1], axis=0)) < 3:
        raise MapError(f"{what}: ring has fewer than 3 distinct corners", file=file, line=line)
    signed = _shoelace(arr)
    tiny = 1e-12 * max(float(np.ptp(arr, axis=0).max()) ** 2, 1e-300)
    ring: Ring = tuple((float(x), float(y)) for x, y in arr)
    poly = Polygon(ring)
    valid = poly.is_valid
    repaired = poly.area if valid else ring_polygon(ring).area
    if abs(signed) <= tiny and repaired <= tiny:
        raise MapError(f"{what}: ring encloses zero area (all vertices on a line?)", file=file, line=line)
    if not valid:
        reason = shapely.is_valid_reason(poly)
        touching_only = abs(repaired - abs(signed)) <= 1e-9 * max(abs(signed), 1.0)
        if not (allow_self_touch and touching_only):
            raise MapError(f"{what}: ring is self-intersecting ({reason})", file=file, line=line)
    return ring


def validate_map(fmap: FloorMap, *, file: str | None = None) -> FloorMap:
    """Check a whole map: rings, size limits, non-empty free space, places and markers.

    Places must lie in free space and have unique non-empty names; markers must have unique
    ids and lie inside the boundary. Size limits come from ``settings.maps`` (max_extent_m per
    side, max_vertices in total). Returns ``fmap`` unchanged or raises MapError.
    """
    from shared.settings import get_settings

    cfg = get_settings().maps
    validate_ring(fmap.boundary, what="boundary", file=file, allow_self_touch=False)
    for i in rings_needing_full_check(fmap.obstacles):
        validate_ring(fmap.obstacles[i], what=f"obstacle #{i + 1}", file=file)
    for i, d in enumerate(fmap.danger_zones):
        if not isinstance(d.name, str) or not d.name:
            raise MapError(f"danger zone #{i + 1} needs a non-empty name", file=file)
        validate_ring(d.ring, what=f"danger zone {d.name!r}", file=file)
    n_vertices = len(fmap.boundary) + sum(len(o) for o in fmap.obstacles) + sum(len(d.ring) for d in fmap.danger_zones)
    if n_vertices > cfg.max_vertices:
        raise MapError(
            f"map has {n_vertices} vertices, more than settings.maps.max_vertices = {cfg.max_vertices}", file=file
        )
    pts = np.array(
        [p for ring in (fmap.boundary, *fmap.obstacles, *(d.ring for d in fmap.danger_zones)) for p in ring], float
    )
    width, height = np.ptp(pts, axis=0)
    if max(width, height) > cfg.max_extent_m:
        raise MapError(
            f"map is {width:g} x {height:g} m, larger than settings.maps.max_extent_m = {cfg.max_extent_m:g} m "
            "per side (wrong units? coordinates must be metres)",
            file=file,
        )
    try:
        free = fmap.free_space
    except GEOSException as exc:
        raise MapError(f"map geometry cannot be computed ({exc})", file=file) from None
    if free.is_empty or free.area <= 0:
        raise MapError("map has no free space: the obstacles cover the whole boundary", file=file)
    names: set[str] = set()
    for p in fmap.places:
        if not isinstance(p.name, str) or not p.name:
            raise MapError("every place needs a non-empty name", file=file)
        if p.name in names:
            raise MapError(f"duplicate place name {p.name!r}", file=file)
        names.add(p.name)
        if not (np.isfinite(p.x) and np.isfinite(p.y)):
            raise MapError(f"place {p.name!r}: coordinates must be finite", file=file)
        if not bool(fmap.contains(p.x, p.y)):
            raise MapError(f"place {p.name!r} at ({p.x:g}, {p.y:g}) is not in the free space", file=file)
    ids: set[int] = set()
    boundary = fmap.boundary_polygon
    for m in fmap.markers:
        if isinstance(m.id, bool) or not isinstance(m.id, (int, np.integer)):
            raise MapError(f"marker id {m.id!r} must be an integer", file=file)
        if m.id in ids:
            raise MapError(f"duplicate marker id {m.id}", file=file)
        ids.add(int(m.id))
        if not (np.isfinite(m.x) and np.isfinite(m.y) and np.isfinite(m.theta)):
            raise MapError(f"marker {m.id}: x, y and theta must be finite", file=file)
        if not boundary.covers(shapely.Point(m.x, m.y)):
            raise MapError(f"marker {m.id} at ({m.x:g}, {m.y:g}) is outside the map boundary", file=file)
    return fmap
