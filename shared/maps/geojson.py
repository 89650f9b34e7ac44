"""GeoJSON (``.geojson`` / ``.json``): reader and the lossless writer.

A ``FeatureCollection``; metres, x right, y up (planar, not WGS84). Each feature's
``properties.kind`` is one of:

========== ============================ =====================================================
kind       geometry                     properties
========== ============================ =====================================================
wall       Polygon, exterior ring only  ``explicit`` (bool, default true): the outer boundary,
                                        at most one; without it the boundary is derived as
                                        for polygon text
obstacle   Polygon (no holes) or        none (``name`` is accepted and ignored)
           MultiPolygon
danger     Polygon (no holes)           ``name`` (required): a danger zone, e.g. stairs
place      Point                        ``name`` (required, unique): a named destination
marker     Point                        ``id`` (integer, required, unique), ``theta``
                                        (radians, default 0): a floor ArUco marker pose
========== ============================ =====================================================

Rings are closed (first position repeated last, to within ``settings.maps.ring_closure_tolerance_m``:
see :mod:`shared.maps.rings`); a position is ``[x, y]`` (a third value is ignored). Top-level foreign members
``name`` (string) and ``meta`` (object of strings)
carry the map name and metadata. :func:`to_geojson` writes exactly this, so
``read_geojson(to_geojson(m)) == m`` with the same ``content_hash``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from shared.common.files import atomic_write_text
from shared.maps.boundary import derive_boundary
from shared.maps.model import DangerZone, FloorMap, MapError, Marker, Place, Ring, validate_map, validate_ring
from shared.maps.rings import RingTally
from shared.maps.sources import guard, is_num, load_json, position

__all__ = ["GEOJSON_KINDS", "read_geojson", "to_geojson", "write_geojson"]

GEOJSON_KINDS = ("wall", "obstacle", "danger", "place", "marker")


def _rings(coords: Any, where: str, file: str | None) -> list[list[tuple[float, float]]]:
    if not isinstance(coords, list) or not coords:
        raise MapError(f"{where}: Polygon coordinates must be a non-empty list of rings", file=file)
    out = []
    for r in coords:
        if not isinstance(r, list):
            raise MapError(f"{where}: a ring must be a list of positions", file=file)
        out.append([position(p, where, file) for p in r])
    return out


def _single_ring(geom: dict[str, Any], where: str, file: str | None, tally: RingTally) -> Ring:
    rings = _rings(geom.get("coordinates"), where, file)
    if len(rings) != 1:
        raise MapError(
            f"{where}: Polygon must have only an exterior ring (holes are not supported: "
            "split it into several obstacles)",
            file=file,
        )
    return validate_ring(tally.clean(rings[0], what=f"{where}: ring", file=file, where=where), what=where, file=file)


@guard
def read_geojson(path_or_dict: str | Path | bytes | Mapping[str, Any]) -> FloorMap:
    """Read a GeoJSON FeatureCollection (kinds in the module docstring)."""
    obj, file, default = load_json(path_or_dict)
    tally = RingTally()
    if not isinstance(obj, dict) or obj.get("type") != "FeatureCollection":
        got = obj.get("type") if isinstance(obj, dict) else type(obj).__name__
        raise MapError(f"GeoJSON top level must be a FeatureCollection, got {str(got)[:40]!r}", file=file)
    feats = obj.get("features")
    if not isinstance(feats, list):
        raise MapError("GeoJSON FeatureCollection needs a 'features' list", file=file)
    name = obj.get("name", default)
    if not isinstance(name, str) or not name:
        raise MapError("GeoJSON 'name' must be a non-empty string", file=file)
    meta_raw = obj.get("meta", {})
    meta: list[tuple[str, str]] = []
    if isinstance(meta_raw, dict):
        items: Iterable[Any] = meta_raw.items()
    elif isinstance(meta_raw, list):
        items = meta_raw
    else:
        raise MapError("GeoJSON 'meta' must be an object of strings", file=file)
    for kv in items:
        if not (isinstance(kv, (list, tuple)) and len(kv) == 2 and all(isinstance(s, str) for s in kv)):
            raise MapError("GeoJSON 'meta' must map strings to strings", file=file)
        meta.append((kv[0], kv[1]))

    wall: Ring | None = None
    explicit = True
    obstacles: list[Ring] = []
    dangers: list[DangerZone] = []
    places: list[Place] = []
    markers: list[Marker] = []
    for i, f in enumerate(feats, start=1):
        where = f"feature #{i}"
        if not isinstance(f, dict) or f.get("type") != "Feature":
            raise MapError(f"{where}: must be an object with \"type\": \"Feature\"", file=file)
        props = f.get("properties")
        if not isinstance(props, dict):
            raise MapError(f"{where}: needs a 'properties' object with 'kind'", file=file)
        kind = props.get("kind")
        if kind is None:
            raise MapError(f"{where}: missing properties.kind (one of: {', '.join(GEOJSON_KINDS)})", file=file)
        if kind not in GEOJSON_KINDS:
            raise MapError(
                f"{where}: unknown kind {str(kind)[:40]!r} (expected one of: {', '.join(GEOJSON_KINDS)})", file=file
            )
        where = f"feature #{i} ({kind})"
        geom = f.get("geometry")
        if not isinstance(geom, dict):
            raise MapError(f"{where}: needs a geometry object", file=file)
        gtype = geom.get("type")
        allowed = {"obstacle": ("Polygon", "MultiPolygon"), "place": ("Point",), "marker": ("Point",)}.get(
            kind, ("Polygon",)
        )
        if gtype not in allowed:
            raise MapError(
                f"{where}: geometry type {str(gtype)[:40]!r} is not allowed (expected {' or '.join(allowed)})",
                file=file,
            )
        if kind == "wall":
            if wall is not None:
                raise MapError(f"{where}: more than one wall (the outer boundary) feature", file=file)
            wall = _single_ring(geom, where, file, tally)
            explicit = props.get("explicit", True)
            if not isinstance(explicit, bool):
                raise MapError(f"{where}: 'explicit' must be true or false", file=file)
        elif kind == "obstacle":
            if gtype == "Polygon":
                obstacles.append(_single_ring(geom, where, file, tally))
            else:
                polys = geom.get("coordinates")
                if not isinstance(polys, list) or not polys:
                    raise MapError(f"{where}: MultiPolygon coordinates must be a non-empty list", file=file)
                for poly in polys:
                    obstacles.append(_single_ring({"coordinates": poly}, where, file, tally))
        elif kind == "danger":
            dname = props.get("name")
            if not isinstance(dname, str) or not dname:
                raise MapError(f"{where}: a danger zone needs a non-empty 'name'", file=file)
            dangers.append(DangerZone(dname, _single_ring(geom, where, file, tally)))
        else:
            x, y = position(geom.get("coordinates"), where, file)
            if kind == "place":
                pname = props.get("name")
                if not isinstance(pname, str) or not pname:
                    raise MapError(f"{where}: a place needs a non-empty 'name'", file=file)
                places.append(Place(pname, x, y))
            else:
                mid = props.get("id")
                if not isinstance(mid, int) or isinstance(mid, bool):
                    raise MapError(f"{where}: a marker needs an integer 'id'", file=file)
                theta = props.get("theta", 0.0)
                if not is_num(theta) or not math.isfinite(float(theta)):
                    raise MapError(f"{where}: marker 'theta' must be a finite number (radians)", file=file)
                markers.append(Marker(mid, x, y, float(theta)))
    if wall is None:
        wall = derive_boundary(obstacles, file=file)
        explicit = False
    fmap = FloorMap(
        name=name,
        boundary=wall,
        obstacles=tuple(obstacles),
        danger_zones=tuple(dangers),
        places=tuple(places),
        markers=tuple(markers),
        boundary_explicit=explicit,
        meta=tuple(meta),
        import_report=tally.report("geojson"),
    )
    return validate_map(fmap, file=file)


def _ring_json(ring: Ring) -> list[list[float]]:
    return [[float(x), float(y)] for x, y in ring]


def to_geojson(fmap: FloorMap) -> dict[str, Any]:
    """The map as a GeoJSON FeatureCollection dict (lossless: see :func:`read_geojson`)."""

    def feat(geom: dict[str, Any], props: dict[str, Any]) -> dict[str, Any]:
        return {"type": "Feature", "properties": props, "geometry": geom}

    features = [
        feat(
            {"type": "Polygon", "coordinates": [_ring_json(fmap.boundary)]},
            {"kind": "wall", "explicit": bool(fmap.boundary_explicit)},
        )
    ]
    features += [feat({"type": "Polygon", "coordinates": [_ring_json(o)]}, {"kind": "obstacle"}) for o in fmap.obstacles]
    features += [
        feat({"type": "Polygon", "coordinates": [_ring_json(d.ring)]}, {"kind": "danger", "name": d.name})
        for d in fmap.danger_zones
    ]
    features += [
        feat({"type": "Point", "coordinates": [float(p.x), float(p.y)]}, {"kind": "place", "name": p.name})
        for p in fmap.places
    ]
    features += [
        feat(
            {"type": "Point", "coordinates": [float(m.x), float(m.y)]},
            {"kind": "marker", "id": int(m.id), "theta": float(m.theta)},
        )
        for m in fmap.markers
    ]
    keys = [k for k, _ in fmap.meta]
    meta: Any = dict(fmap.meta) if len(set(keys)) == len(keys) else [list(kv) for kv in fmap.meta]
    return {"type": "FeatureCollection", "name": fmap.name, "meta": meta, "features": features}


def write_geojson(fmap: FloorMap, path: str | Path) -> Path:
    """Write :func:`to_geojson` to ``path`` (UTF-8, indented, atomically); returns the path."""
    p = Path(path)
    atomic_write_text(p, json.dumps(to_geojson(fmap), indent=1, allow_nan=False) + "\n")
    return p
