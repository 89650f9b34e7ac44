"""Map importers and the exporter: polygon text, GeoJSON, ROS map_server, marker lists.

Every importer returns a validated, immutable :class:`shared.maps.model.FloorMap` or raises
:class:`shared.maps.model.MapError` (``file``, ``line`` where it applies, and a ``reason``). No other
exception escapes an importer, whatever bytes it is given, and a map is never half parsed.

Polygon text (``.txt``, the reference maps)
-------------------------------------------
Repeated blocks: a line with a vertex count ``N`` (a positive integer), then ``N`` lines
``x y`` (whitespace separated, metres). Each block is one closed obstacle polygon: its last
vertex repeats the first. Blank lines are ignored, ``#`` starts a comment. A ring may touch
itself (the zero-width "keyhole" slit that turns a wall outline into one ring, as in
``square.txt`` / ``void.txt``) but its edges may not cross.

The files have no explicit outer boundary, so the importer derives one:

1. the outline: when one connected piece of the obstacle union has holes and its outer face
   surrounds every other obstacle – an enclosing wall (``square.txt``, ``void.txt``,
   ``Povo1_floor1.txt``) – the outline is that outer face, so whatever lies outside the
   building is never free; otherwise the outline is the bounding box of every vertex
   (``cross.txt``: four 8x8 m blocks in a 20x20 m square; ``povo2Atrium.txt``, ``test.txt``,
   ``povo1LabEntrance.txt``, ``povo2Elevators.txt``). Openings to the box edge are doorways
   that the box edge closes.
2. the boundary is the outer ring of the **largest connected piece** of ``outline − obstacles``:
   the area where people walk. Pieces cut off from it are dropped: the rooms and the outside
   behind the thick corridor walls of ``povo1LabEntrance.txt`` (4 pieces, 75.5 m²), the 2 m²
   notch of ``test.txt`` closed by the box edge. Free pockets enclosed *inside* the main piece
   (a room walled in on every side) stay. ``cross.txt`` keeps 400 − 4·64 = 144 m².

``boundary_explicit`` is ``False``; the obstacles are kept exactly as in the file. :func:`read_map` and :func:`load_bundled`
additionally read a sidecar ``<stem>.places.json`` next to the map (see below).

GeoJSON (``.geojson`` / ``.json``)
----------------------------------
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

Rings are closed (first position repeated last); a position is ``[x, y]`` (a third value
is ignored). Top-level foreign members ``name`` (string) and ``meta`` (object of strings)
carry the map name and metadata. :func:`to_geojson` writes exactly this, so
``read_geojson(to_geojson(m)) == m`` with the same ``content_hash``.

ROS map_server (``.yaml`` + image)
----------------------------------
Fields: ``image`` (path relative to the YAML), ``resolution`` (m/pixel), ``origin``
``[x, y, yaw]`` (pose of the lower-left pixel corner), ``negate`` (0/1), ``occupied_thresh``,
``free_thresh``, ``mode`` (``trinary`` or ``scale``; ``raw`` is refused). Images: PGM ``P5``
(binary) and ``P2`` (ASCII), 8- or 16-bit, natively; PNG/BMP through Pillow. As in
map_server, a pixel's occupancy is ``p = (maxval − v)/maxval`` (``v/maxval`` when negated);
only ``p < free_thresh`` is free: occupied **and unknown** cells are obstacles. Obstacle
cells are merged into rectangles (row runs stacked vertically), unioned, simplified by
``settings.maps.occupancy_simplify_m`` and cut into hole-free rings; the boundary is the image
extent (``boundary_explicit=True``).

Markers (``povo2Atrium_markers.json``)
--------------------------------------
``{"cmd": "set_qr_pos", "value": [{"id": 21, "theta": 0, "x": -3.6, "y": 1.6}, ...]}`` (a bare
list of the same objects is accepted too). The reference README says the poses are in the
"robot-map frame shifted by the map's offset". Checked against ``povo2Atrium.txt``: with no
shift all 25 markers lie in the atrium free space, at least 0.6 m from any obstacle, on a
1.6 x 0.8 m grid through the hall and the south corridor; the set of shifts that keeps every
marker in free space is only dx ∈ [−0.5, 1.0], dy ∈ [−0.8, 0.7] m and contains 0. So the
offset is already applied in the published file and the bundled map uses a zero shift (the
sidecar's ``markers.offset`` can change it).

Sidecar ``<stem>.places.json``
------------------------------
``{"places": [{"name", "x", "y"}], "danger_zones": [{"name", "ring": [[x, y], ...]}],
"markers": {"file": "<stem>_markers.json", "offset": [dx, dy]}}`` – every key optional;
without ``markers`` a ``<stem>_markers.json`` beside the map is attached with zero offset.
The bundled ``povo2Atrium`` danger zone ("stairs") is illustrative, not surveyed.
"""

from __future__ import annotations

import dataclasses
import functools
import io
import json
import math
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Any, NoReturn, ParamSpec, TypeVar

import numpy as np
import shapely
from shapely.geometry import Polygon, box
from shapely.ops import unary_union

from shared.maps.model import (
    BUNDLED,
    _rings_needing_full_check,
    DangerZone,
    FloorMap,
    MapError,
    Marker,
    Place,
    Ring,
    bundled_map_path,
    ring_polygon,
    union_disjoint_groups,
    validate_map,
    validate_ring,
)

__all__ = [
    "GEOJSON_KINDS",
    "load_bundled",
    "plot_map",
    "read_geojson",
    "read_map",
    "read_markers_json",
    "read_polygon_txt",
    "read_ros_bytes",
    "read_ros_yaml",
    "to_geojson",
    "with_danger_zones",
    "with_markers",
    "with_places",
    "write_geojson",
]

GEOJSON_KINDS = ("wall", "obstacle", "danger", "place", "marker")
MAX_TEXT_BYTES = 64 * 1024 * 1024  # a text/JSON/YAML map larger than this is refused
MAX_YAML_BYTES = 1024 * 1024
MAX_PIXELS = 50_000_000  # ~7000 x 7000 cells

P = ParamSpec("P")
T = TypeVar("T")


def _settings() -> Any:
    from shared.settings import get_settings

    return get_settings().maps


def _guard(func: Callable[P, T]) -> Callable[P, T]:
    """Last-resort net: an importer lets only MapError escape (bugs still show their type)."""

    @functools.wraps(func)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> T:
        try:
            return func(*args, **kwargs)
        except MapError:
            raise
        except RecursionError:
            raise MapError("input is nested too deeply to read") from None
        except MemoryError:
            raise MapError("input is too large to load") from None
        except Exception as exc:  # noqa: BLE001 - the contract is MapError only
            raise MapError(f"cannot read map ({type(exc).__name__}: {exc})") from exc

    return wrapper


# ---------------------------------------------------------------------- sources
def _looks_like_path(s: str) -> bool:
    if "\n" in s or len(s) >= 4096 or not s.strip():
        return False
    return Path(s).is_file() or re.search(r"\.[A-Za-z][A-Za-z0-9]{0,7}$", s) is not None


def _read_bytes(path: Path, limit: int = MAX_TEXT_BYTES) -> bytes:
    try:
        if not path.is_file():
            raise MapError("no such file", file=str(path))
        size = path.stat().st_size
        if size > limit:
            raise MapError(f"file is {size} bytes, more than the {limit} byte limit", file=str(path))
        return path.read_bytes()
    except OSError as exc:
        raise MapError(f"cannot read file ({exc.strerror or exc})", file=str(path)) from None


def _decode(data: bytes, file: str | None) -> str:
    if len(data) > MAX_TEXT_BYTES:
        raise MapError(f"input is {len(data)} bytes, more than the {MAX_TEXT_BYTES} byte limit", file=file)
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise MapError(f"not UTF-8 text (bad byte 0x{data[exc.start]:02x})", file=file, line=line) from None
    if "\x00" in text:
        line = text[: text.index("\x00")].count("\n") + 1
        raise MapError("binary data (NUL byte) in a text map", file=file, line=line)
    return text


def _text_source(src: str | Path | bytes | bytearray) -> tuple[str, str | None, str]:
    """(text, file label or None, default name)."""
    if isinstance(src, (bytes, bytearray)):
        return _decode(bytes(src), None), None, "unnamed"
    if isinstance(src, Path) or (isinstance(src, str) and _looks_like_path(src)):
        p = Path(src)
        return _decode(_read_bytes(p), str(p)), str(p), p.stem.split(".")[0] or "unnamed"
    if isinstance(src, str):
        if "\x00" in src:
            raise MapError("binary data (NUL byte) in a text map")
        return src, None, "unnamed"
    raise MapError(f"expected a path, text or bytes, got {type(src).__name__}")


# ---------------------------------------------------------------------- derived boundary
def _bbox_ring(minx: float, miny: float, maxx: float, maxy: float) -> Ring:
    return ((minx, miny), (maxx, miny), (maxx, maxy), (minx, maxy), (minx, miny))


def derive_boundary(obstacles: Sequence[Ring], *, file: str | None = None) -> Ring:
    """Outer boundary of a map without one (rule in the module docstring).

    The candidate outline is the outer face of an enclosing wall, else the bounding box of every
    vertex; the boundary is the outer ring of the largest connected piece of free space in it.
    """
    if not obstacles:
        raise MapError("map has no obstacles and no wall: nothing defines its extent", file=file)
    pts = np.array([p for ring in obstacles for p in ring], float)
    minx, miny = pts.min(axis=0)
    maxx, maxy = pts.max(axis=0)
    if maxx <= minx or maxy <= miny:
        raise MapError("map has zero extent", file=file)
    limit = _settings().max_extent_m
    if max(maxx - minx, maxy - miny) > limit:
        raise MapError(
            f"map is {maxx - minx:g} x {maxy - miny:g} m, larger than settings.maps.max_extent_m = {limit:g} m "
            "per side (wrong units? coordinates must be metres)",
            file=file,
        )
    union = unary_union([ring_polygon(o) for o in obstacles])
    parts = [g for g in shapely.get_parts(union) if g.geom_type == "Polygon"]
    outline: Polygon = box(float(minx), float(miny), float(maxx), float(maxy))
    enclosing = [g for g in parts if len(g.interiors) > 0]
    if enclosing:
        wall = max(enclosing, key=lambda g: Polygon(g.exterior).area)
        face = Polygon(wall.exterior)
        grown = face.buffer(1e-9 * max(maxx - minx, maxy - miny))
        if all(g is wall or grown.covers(g) for g in parts):
            outline = face
    free = outline.difference(union)
    pieces = [g for g in shapely.get_parts(free) if g.geom_type == "Polygon" and g.area > 0]
    if not pieces:
        raise MapError("map has no free space: the obstacles cover their whole extent", file=file)
    main = max(pieces, key=lambda g: g.area)
    return tuple((float(x), float(y)) for x, y in main.exterior.coords)


# ---------------------------------------------------------------------- polygon text
_INT_RE = re.compile(r"^[+-]?\d+$")


def _parse_polygon_text(text: str, file: str | None) -> list[Ring]:
    cfg = _settings()
    rings: list[Ring] = []
    total = 0
    expected = 0  # vertices still expected in the current block (0 = expecting a count)
    block_line = 0
    count = 0
    pts: list[tuple[float, float]] = []
    last_line = 0
    for lineno, raw in enumerate(text.split("\n"), start=1):
        s = raw.split("#", 1)[0].strip()
        if not s:
            continue
        last_line = lineno
        toks = s.split()
        if expected == 0:
            if len(toks) != 1:
                hint = ""
                if len(toks) == 2 and rings:
                    hint = f" (an 'x y' vertex line: does the block at line {block_line} declare too few vertices?)"
                raise MapError(
                    f"expected a vertex count (one integer), found {len(toks)} tokens {s[:60]!r}{hint}",
                    file=file,
                    line=lineno,
                )
            tok = toks[0]
            if not _INT_RE.match(tok) or len(tok) > 12:
                raise MapError(f"vertex count {tok[:40]!r} is not an integer", file=file, line=lineno)
            n = int(tok)
            if n <= 0:
                raise MapError(f"vertex count must be positive, got {n}", file=file, line=lineno)
            if n < 4:
                raise MapError(
                    f"a closed polygon needs at least 4 vertices (3 corners + the repeated first), got {n}",
                    file=file,
                    line=lineno,
                )
            if total + n > cfg.max_vertices:
                raise MapError(
                    f"map would have more than settings.maps.max_vertices = {cfg.max_vertices} vertices",
                    file=file,
                    line=lineno,
                )
            expected, count, block_line, pts = n, n, lineno, []
            continue
        if len(toks) != 2:
            if len(toks) == 1 and _INT_RE.match(toks[0]):
                raise MapError(
                    f"vertex count mismatch: the block at line {block_line} declares {count} vertices "
                    f"but only {len(pts)} precede the count {toks[0]!r}",
                    file=file,
                    line=lineno,
                )
            raise MapError(f"expected a vertex 'x y', found {len(toks)} tokens {s[:60]!r}", file=file, line=lineno)
        xy: list[float] = []
        for tok in toks:
            try:
                v = float(tok)
            except ValueError:
                raise MapError(f"non-numeric coordinate {tok[:40]!r}", file=file, line=lineno) from None
            if not math.isfinite(v):
                raise MapError(f"coordinate {tok[:40]!r} is not finite (NaN/inf are not allowed)", file=file, line=lineno)
            xy.append(v)
        pts.append((xy[0], xy[1]))
        expected -= 1
        if expected == 0:
            if pts[0] != pts[-1]:
                raise MapError(
                    f"ring of the block at line {block_line} is not closed: last vertex "
                    f"({pts[-1][0]:g}, {pts[-1][1]:g}) differs from the first ({pts[0][0]:g}, {pts[0][1]:g}) "
                    f"(or the vertex count {count} is wrong)",
                    file=file,
                    line=lineno,
                )
            rings.append(validate_ring(pts, what=f"polygon of the block at line {block_line}", file=file, line=block_line))
            total += count
    if expected:
        raise MapError(
            f"truncated file: the block at line {block_line} declares {count} vertices but the file ends "
            f"after {len(pts)}",
            file=file,
            line=last_line or block_line,
        )
    if not rings:
        raise MapError("empty map: no polygon blocks (expected a vertex count, then 'x y' lines)", file=file)
    return rings


@_guard
def read_polygon_txt(path_or_text: str | Path | bytes, name: str | None = None) -> FloorMap:
    """Read the polygon text format. A ``Path`` (or a str naming a file) is read from disk;
    other strings and bytes are the content itself."""
    text, file, default = _text_source(path_or_text)
    rings = _parse_polygon_text(text, file)
    boundary = derive_boundary(rings, file=file)
    fmap = FloorMap(name=name or default, boundary=boundary, obstacles=tuple(rings), boundary_explicit=False)
    return validate_map(fmap, file=file)


# ---------------------------------------------------------------------- GeoJSON
def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _position(v: Any, where: str, file: str | None) -> tuple[float, float]:
    if not isinstance(v, list) or len(v) not in (2, 3) or not all(_is_num(c) for c in v):
        raise MapError(f"{where}: a position must be [x, y] numbers, got {json.dumps(v)[:60]}", file=file)
    x, y = float(v[0]), float(v[1])
    if not (math.isfinite(x) and math.isfinite(y)):
        raise MapError(f"{where}: coordinates must be finite", file=file)
    return x, y


def _rings(coords: Any, where: str, file: str | None) -> list[list[tuple[float, float]]]:
    if not isinstance(coords, list) or not coords:
        raise MapError(f"{where}: Polygon coordinates must be a non-empty list of rings", file=file)
    out = []
    for r in coords:
        if not isinstance(r, list):
            raise MapError(f"{where}: a ring must be a list of positions", file=file)
        out.append([_position(p, where, file) for p in r])
    return out


def _single_ring(geom: dict[str, Any], where: str, file: str | None) -> Ring:
    rings = _rings(geom.get("coordinates"), where, file)
    if len(rings) != 1:
        raise MapError(
            f"{where}: Polygon must have only an exterior ring (holes are not supported: "
            "split it into several obstacles)",
            file=file,
        )
    return validate_ring(rings[0], what=where, file=file)


def _load_json(src: Any) -> tuple[Any, str | None, str]:
    if isinstance(src, (dict, list)):
        return src, None, "unnamed"
    text, file, default = _text_source(src)

    def bad_constant(c: str) -> NoReturn:
        raise MapError(f"JSON constant {c} is not allowed (coordinates must be finite)", file=file)

    try:
        return json.loads(text, parse_constant=bad_constant), file, default
    except json.JSONDecodeError as exc:
        raise MapError(f"invalid JSON: {exc.msg} (column {exc.colno})", file=file, line=exc.lineno) from None


@_guard
def read_geojson(path_or_dict: str | Path | bytes | Mapping[str, Any]) -> FloorMap:
    """Read a GeoJSON FeatureCollection (kinds in the module docstring)."""
    obj, file, default = _load_json(path_or_dict)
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
            wall = _single_ring(geom, where, file)
            explicit = props.get("explicit", True)
            if not isinstance(explicit, bool):
                raise MapError(f"{where}: 'explicit' must be true or false", file=file)
        elif kind == "obstacle":
            if gtype == "Polygon":
                obstacles.append(_single_ring(geom, where, file))
            else:
                polys = geom.get("coordinates")
                if not isinstance(polys, list) or not polys:
                    raise MapError(f"{where}: MultiPolygon coordinates must be a non-empty list", file=file)
                for poly in polys:
                    obstacles.append(_single_ring({"coordinates": poly}, where, file))
        elif kind == "danger":
            dname = props.get("name")
            if not isinstance(dname, str) or not dname:
                raise MapError(f"{where}: a danger zone needs a non-empty 'name'", file=file)
            dangers.append(DangerZone(dname, _single_ring(geom, where, file)))
        else:
            x, y = _position(geom.get("coordinates"), where, file)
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
                if not _is_num(theta) or not math.isfinite(float(theta)):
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
    """Write :func:`to_geojson` to ``path`` (UTF-8, indented); returns the path."""
    p = Path(path)
    p.write_text(json.dumps(to_geojson(fmap), indent=1, allow_nan=False) + "\n", encoding="utf-8")
    return p


# ---------------------------------------------------------------------- ROS map_server
_PGM_WS = b" \t\n\r\x0b\x0c"


def _parse_pgm(data: bytes, file: str | None) -> tuple[np.ndarray, int]:
    """(image rows top to bottom as int array, maxval)."""
    magic = data[:2]
    if magic not in (b"P5", b"P2"):
        if magic[:1] == b"P" and magic[1:2] in b"1346":
            raise MapError(f"image is a Netpbm {magic.decode('ascii')} file; only grey PGM (P5, P2) is supported", file=file)
        raise MapError(f"not a PGM image (header starts with {data[:8]!r}, expected P5 or P2)", file=file)
    i = 2
    vals: list[int] = []
    n = len(data)
    while len(vals) < 3:
        if i >= n:
            raise MapError("PGM header truncated (needs width, height and maxval)", file=file)
        c = data[i : i + 1]
        if c in (b" ", b"\t", b"\n", b"\r", b"\x0b", b"\x0c"):
            i += 1
            continue
        if c == b"#":
            j = data.find(b"\n", i)
            i = n if j < 0 else j + 1
            continue
        j = i
        while j < n and data[j : j + 1].isdigit():
            j += 1
        if j == i or (j < n and data[j] not in _PGM_WS and data[j : j + 1] != b"#"):
            raise MapError(f"PGM header: bad token {data[i:i + 12]!r} (expected an integer)", file=file)
        if j - i > 9:
            raise MapError("PGM header: number too large", file=file)
        vals.append(int(data[i:j]))
        i = j
    w, h, maxval = vals
    if w <= 0 or h <= 0:
        raise MapError(f"PGM header: size {w} x {h} must be positive", file=file)
    if w * h > MAX_PIXELS:
        raise MapError(f"PGM image {w} x {h} has more than {MAX_PIXELS} pixels", file=file)
    if not 0 < maxval < 65536:
        raise MapError(f"PGM header: maxval {maxval} must be 1..65535", file=file)
    if i >= n or data[i] not in _PGM_WS:
        raise MapError("PGM header must end with one whitespace byte before the pixels", file=file)
    i += 1
    if magic == b"P5":
        bps = 1 if maxval < 256 else 2
        need = w * h * bps
        if n - i < need:
            raise MapError(f"PGM pixels truncated: {n - i} bytes, expected {need} for {w} x {h}", file=file)
        img = np.frombuffer(data, dtype=np.uint8 if bps == 1 else ">u2", count=w * h, offset=i).astype(np.int64)
    else:
        body = re.sub(rb"#[^\n]*", b"", data[i:])
        toks = body.split()
        if len(toks) < w * h:
            raise MapError(f"PGM pixels truncated: {len(toks)} values, expected {w * h} for {w} x {h}", file=file)
        arr = np.array(toks[: w * h])
        if not np.char.isdigit(arr).all():
            raise MapError("PGM (P2) pixels must be non-negative integers", file=file)
        if (np.char.str_len(arr) > 9).any():
            raise MapError("PGM (P2) pixel value too large", file=file)
        img = arr.astype(np.int64)
    if int(img.max()) > maxval:
        raise MapError(f"PGM pixel value {int(img.max())} exceeds maxval {maxval}", file=file)
    return img.reshape(h, w), maxval


def _decode_image(data: bytes, file: str | None) -> tuple[np.ndarray, int]:
    if data[:1] == b"P":
        return _parse_pgm(data, file)
    if data[:8] == b"\x89PNG\r\n\x1a\n" or data[:2] == b"BM":
        from PIL import Image

        try:
            with Image.open(io.BytesIO(data)) as im:
                if im.width * im.height > MAX_PIXELS:
                    raise MapError(f"image {im.width} x {im.height} has more than {MAX_PIXELS} pixels", file=file)
                grey = im.convert("I;16" if im.mode in ("I;16", "I") else "L")
                arr = np.asarray(grey, dtype=np.int64)
                return arr, 65535 if grey.mode == "I;16" else 255
        except MapError:
            raise
        except Exception as exc:  # noqa: BLE001 - Pillow raises many types for bad bytes
            raise MapError(f"cannot decode image ({exc})", file=file) from None
    if not data:
        raise MapError("image is empty", file=file)
    raise MapError(f"not a PGM image (header starts with {data[:8]!r}, expected P5 or P2)", file=file)


def _yaml_fields(y: Any, file: str | None) -> dict[str, Any]:
    if not isinstance(y, dict):
        raise MapError("ROS map YAML must be a mapping with image, resolution, origin, ...", file=file)

    def num(key: str, default: float | None = None) -> float:
        if key not in y:
            if default is None:
                raise MapError(f"ROS map YAML: missing field {key!r}", file=file)
            return default
        v = y[key]
        if not _is_num(v) or not math.isfinite(float(v)):
            raise MapError(f"ROS map YAML: {key!r} must be a finite number, got {str(v)[:40]!r}", file=file)
        return float(v)

    res = num("resolution")
    if res <= 0:
        raise MapError(f"ROS map YAML: 'resolution' must be > 0 m/pixel, got {res:g}", file=file)
    origin = y.get("origin")
    if not (
        isinstance(origin, list)
        and len(origin) in (2, 3)
        and all(_is_num(v) and math.isfinite(float(v)) for v in origin)
    ):
        raise MapError(f"ROS map YAML: 'origin' must be [x, y, yaw] numbers, got {str(origin)[:60]!r}", file=file)
    negate = y.get("negate", 0)
    if negate not in (0, 1) or (not isinstance(negate, (int, bool))):
        raise MapError(f"ROS map YAML: 'negate' must be 0 or 1, got {str(negate)[:20]!r}", file=file)
    occ = num("occupied_thresh", 0.65)
    free = num("free_thresh", 0.196)
    if not (0.0 <= free <= occ <= 1.0):
        raise MapError(
            f"ROS map YAML: need 0 <= free_thresh ({free:g}) <= occupied_thresh ({occ:g}) <= 1", file=file
        )
    mode = y.get("mode", "trinary")
    if mode not in ("trinary", "scale"):
        raise MapError(f"ROS map YAML: mode {str(mode)[:20]!r} is not supported (trinary or scale)", file=file)
    image = y.get("image")
    if not isinstance(image, str) or not image:
        raise MapError("ROS map YAML: missing field 'image' (the PGM file name)", file=file)
    ox, oy = float(origin[0]), float(origin[1])
    yaw = float(origin[2]) if len(origin) == 3 else 0.0
    return {"image": image, "res": res, "origin": (ox, oy, yaw), "negate": bool(negate), "occ": occ, "free": free}


def _parse_yaml(data: bytes, file: str | None) -> dict[str, Any]:
    import yaml

    if len(data) > MAX_YAML_BYTES:
        raise MapError(f"ROS map YAML is {len(data)} bytes, more than {MAX_YAML_BYTES}", file=file)
    text = _decode(data, file)
    try:
        y = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = mark.line + 1 if mark is not None else None
        raise MapError(f"invalid YAML: {getattr(exc, 'problem', None) or exc}", file=file, line=line) from None
    return _yaml_fields(y, file)


def _strip_cut(poly: Polygon) -> list[Polygon]:
    """Cut a polygon with holes into hole-free pieces by vertical strips through every hole."""
    xs: list[float] = []
    for hole in poly.interiors:
        hp = Polygon(hole)
        rp = hp.representative_point()
        minx, _, maxx, _ = hp.bounds
        seg = hp.intersection(shapely.LineString([(minx - 1, rp.y), (maxx + 1, rp.y)]))
        cut = rp.x
        for g in shapely.get_parts(seg):
            if g.geom_type == "LineString" and g.distance(rp) < 1e-12:
                a, b = g.coords[0][0], g.coords[-1][0]
                cut = 0.5 * (a + b)
        xs.append(cut)
    minx, miny, maxx, maxy = poly.bounds
    edges = sorted({minx, maxx, *xs})
    strips = shapely.box(np.array(edges[:-1]), miny - 1, np.array(edges[1:]), maxy + 1)
    out: list[Polygon] = []
    for piece in shapely.intersection(poly, strips):
        for g in shapely.get_parts(piece):
            if g.geom_type != "Polygon" or g.area <= 0:
                continue
            if g.interiors:  # degenerate cut: try again on this piece
                out.extend(_strip_cut(g))
            else:
                out.append(g)
    return out


def _occupancy_rings(obstacle: np.ndarray, res: float, tol: float) -> list[Polygon]:
    """Obstacle cells (rows top→bottom) → hole-free polygons in metres, image lower-left at (0, 0)."""
    o = obstacle[::-1].astype(np.int8)  # row 0 = bottom
    d = np.diff(np.pad(o, ((0, 0), (1, 1))), axis=1)
    r, s = np.nonzero(d == 1)
    _, e = np.nonzero(d == -1)
    if len(r) == 0:
        return []
    order = np.lexsort((r, e, s))
    r, s, e = r[order], s[order], e[order]
    brk = np.ones(len(r), bool)
    brk[1:] = (s[1:] != s[:-1]) | (e[1:] != e[:-1]) | (r[1:] != r[:-1] + 1)
    first = np.nonzero(brk)[0]
    last = np.r_[first[1:], len(r)] - 1
    boxes = shapely.box(s[first] * res, r[first] * res, e[first] * res, (r[last] + 1) * res)
    parts = shapely.get_parts(union_disjoint_groups(list(boxes)))
    if tol > 0:
        parts = shapely.simplify(parts, tol, preserve_topology=True)
    out: list[Polygon] = []
    for g in parts:
        if not g.is_valid:
            g = shapely.make_valid(g)
        for p in shapely.get_parts(g):
            if p.geom_type != "Polygon" or p.area <= 0:
                continue
            out.extend(_strip_cut(p) if p.interiors else [p])
    return out


def _ros_map(fields: dict[str, Any], image: bytes, name: str, file: str | None) -> FloorMap:
    cfg = _settings()
    img, maxval = _decode_image(image, file)
    h, w = img.shape
    res = fields["res"]
    if max(w, h) * res > cfg.max_extent_m:
        raise MapError(
            f"occupancy map is {w * res:g} x {h * res:g} m, larger than settings.maps.max_extent_m = "
            f"{cfg.max_extent_m:g} m (check 'resolution')",
            file=file,
        )
    p = img / maxval if fields["negate"] else (maxval - img) / maxval
    obstacle = ~(p < fields["free"])  # occupied and unknown cells are obstacles
    if obstacle.all():
        raise MapError("occupancy map has no free cells (check negate / free_thresh)", file=file)
    polys = _occupancy_rings(obstacle, res, cfg.occupancy_simplify_m)
    ox, oy, yaw = fields["origin"]
    c, sn = math.cos(yaw), math.sin(yaw)

    def tf(xy: np.ndarray) -> np.ndarray:
        return np.column_stack([ox + c * xy[:, 0] - sn * xy[:, 1], oy + sn * xy[:, 0] + c * xy[:, 1]])

    def ring_of(coords: np.ndarray) -> Ring:
        t = tf(np.asarray(coords, float))
        t[-1] = t[0]
        return tuple((float(x), float(y)) for x, y in t)

    W, H = w * res, h * res
    boundary = ring_of(np.array(_bbox_ring(0.0, 0.0, W, H)))
    candidates = [ring_of(np.asarray(poly.exterior.coords)) for poly in polys]
    suspect = set(_rings_needing_full_check(tuple(candidates)))
    obstacles = []
    for i, ring in enumerate(candidates):
        if i in suspect:
            try:
                ring = validate_ring(ring, what="occupancy obstacle", file=file)
            except MapError:
                continue  # a sliver left by simplification/cutting: nothing to avoid
        obstacles.append(ring)
    meta = (
        ("format", "ros-map"),
        ("resolution", repr(res)),
        ("origin", ",".join(repr(v) for v in fields["origin"])),
        ("size_px", f"{w}x{h}"),
    )
    fmap = FloorMap(name=name, boundary=boundary, obstacles=tuple(obstacles), boundary_explicit=True, meta=meta)
    return validate_map(fmap, file=file)


@_guard
def read_ros_yaml(yaml_path: str | Path) -> FloorMap:
    """Read a ROS map_server map: the YAML file and the image it names (relative to it)."""
    yp = Path(yaml_path)
    fields = _parse_yaml(_read_bytes(yp, MAX_YAML_BYTES), str(yp))
    ip = Path(fields["image"])
    if not ip.is_absolute():
        ip = yp.parent / ip
    if not ip.is_file():
        raise MapError(f"image file {fields['image']!r} named by the YAML does not exist ({ip})", file=str(yp))
    image = _read_bytes(ip, limit=4 * MAX_PIXELS + 4096)
    return _ros_map(fields, image, yp.stem or "ros-map", str(ip))


@_guard
def read_ros_bytes(yaml_bytes: bytes, pgm_bytes: bytes, name: str = "upload") -> FloorMap:
    """Read a ROS map from uploaded bytes (the YAML's ``image`` field is not opened)."""
    if not isinstance(yaml_bytes, (bytes, bytearray)) or not isinstance(pgm_bytes, (bytes, bytearray)):
        raise MapError("read_ros_bytes needs the YAML and the image as bytes")
    fields = _parse_yaml(bytes(yaml_bytes), "<yaml>")
    return _ros_map(fields, bytes(pgm_bytes), name or "upload", "<image>")


# ---------------------------------------------------------------------- markers, places, sidecars
@_guard
def read_markers_json(path_or_obj: str | Path | bytes | Mapping[str, Any] | list[Any]) -> tuple[Marker, ...]:
    """Read ``{"cmd": "set_qr_pos", "value": [{"id", "theta", "x", "y"}, ...]}`` (or the bare list)."""
    obj, file, _ = _load_json(path_or_obj)
    if isinstance(obj, dict):
        if "cmd" in obj and obj["cmd"] != "set_qr_pos":
            raise MapError(f"markers JSON: 'cmd' must be 'set_qr_pos', got {str(obj['cmd'])[:40]!r}", file=file)
        obj = obj.get("value")
    if not isinstance(obj, list):
        raise MapError("markers JSON: expected {'cmd': 'set_qr_pos', 'value': [...]} or a list of markers", file=file)
    out: list[Marker] = []
    seen: set[int] = set()
    for i, m in enumerate(obj, start=1):
        if not isinstance(m, dict):
            raise MapError(f"marker #{i}: must be an object with id, x, y, theta", file=file)
        mid = m.get("id")
        if not isinstance(mid, int) or isinstance(mid, bool):
            raise MapError(f"marker #{i}: 'id' must be an integer, got {str(mid)[:20]!r}", file=file)
        if mid in seen:
            raise MapError(f"marker #{i}: duplicate id {mid}", file=file)
        seen.add(mid)
        vals = []
        for key, default in (("x", None), ("y", None), ("theta", 0.0)):
            v = m.get(key, default)
            if not _is_num(v) or not math.isfinite(float(v)):
                raise MapError(f"marker {mid}: {key!r} must be a finite number", file=file)
            vals.append(float(v))
        out.append(Marker(mid, vals[0], vals[1], vals[2]))
    return tuple(out)


def _as_place(p: Any) -> Place:
    if isinstance(p, Place):
        return p
    if isinstance(p, Mapping):
        name, x, y = p.get("name"), p.get("x"), p.get("y")
    elif isinstance(p, (tuple, list)) and len(p) == 3:
        name, x, y = p
    else:
        raise MapError(f"a place must be Place, (name, x, y) or {{name, x, y}}, got {str(p)[:60]!r}")
    if not isinstance(name, str) or not _is_num(x) or not _is_num(y):
        raise MapError(f"a place needs a string name and numeric x, y, got {str(p)[:60]!r}")
    return Place(name, float(x), float(y))


def with_places(fmap: FloorMap, places: Iterable[Any], *, replace: bool = False) -> FloorMap:
    """A copy with ``places`` added (or replacing the existing ones); validated."""
    new = tuple(_as_place(p) for p in places)
    return validate_map(dataclasses.replace(fmap, places=new if replace else fmap.places + new))


def with_markers(
    fmap: FloorMap, markers: Iterable[Marker], *, offset: tuple[float, float] = (0.0, 0.0), replace: bool = True
) -> FloorMap:
    """A copy with ``markers`` shifted by ``offset`` (metres) attached; validated."""
    dx, dy = float(offset[0]), float(offset[1])
    new = tuple(Marker(m.id, m.x + dx, m.y + dy, m.theta) for m in markers)
    return validate_map(dataclasses.replace(fmap, markers=new if replace else fmap.markers + new))


def with_danger_zones(fmap: FloorMap, zones: Iterable[DangerZone], *, replace: bool = False) -> FloorMap:
    """A copy with danger zones added; validated."""
    new = tuple(zones)
    return validate_map(dataclasses.replace(fmap, danger_zones=new if replace else fmap.danger_zones + new))


def _apply_sidecars(fmap: FloorMap, map_path: Path) -> FloorMap:
    stem = map_path.name[: -len(map_path.suffix)] if map_path.suffix else map_path.name
    side = map_path.with_name(f"{stem}.places.json")
    markers_spec: Any = None
    if side.is_file():
        obj, file, _ = _load_json(side)
        if not isinstance(obj, dict):
            raise MapError("sidecar must be an object with places / danger_zones / markers", file=file)
        places = obj.get("places", [])
        zones = obj.get("danger_zones", [])
        if not isinstance(places, list) or not isinstance(zones, list):
            raise MapError("sidecar 'places' and 'danger_zones' must be lists", file=file)
        try:
            dz = []
            for z in zones:
                if not isinstance(z, dict) or not isinstance(z.get("ring"), list):
                    raise MapError("a danger zone needs 'name' and 'ring' [[x, y], ...]")
                ring = [_position(p, f"danger zone {z.get('name')!r}", file) for p in z["ring"]]
                dz.append(DangerZone(str(z.get("name", "")), validate_ring(ring, what="danger zone", file=file)))
            fmap = dataclasses.replace(
                fmap, places=fmap.places + tuple(_as_place(p) for p in places), danger_zones=fmap.danger_zones + tuple(dz)
            )
        except MapError as exc:
            raise MapError(exc.reason, file=file) from None
        markers_spec = obj.get("markers")
    if markers_spec is not None:
        if not isinstance(markers_spec, dict) or not isinstance(markers_spec.get("file"), str):
            raise MapError("sidecar 'markers' must be {'file': ..., 'offset': [dx, dy]}", file=str(side))
        off = markers_spec.get("offset", [0.0, 0.0])
        if not (isinstance(off, list) and len(off) == 2 and all(_is_num(v) for v in off)):
            raise MapError("sidecar markers 'offset' must be [dx, dy]", file=str(side))
        mfile = map_path.with_name(markers_spec["file"])
        fmap = with_markers(fmap, read_markers_json(mfile), offset=(off[0], off[1]))
    else:
        mfile = map_path.with_name(f"{stem}_markers.json")
        if mfile.is_file():
            fmap = with_markers(fmap, read_markers_json(mfile))
    return validate_map(fmap, file=str(map_path))


@_guard
def read_map(path: str | Path, *, sidecars: bool = True) -> FloorMap:
    """Read any supported map file, chosen by suffix: .txt, .geojson/.json, .yaml/.yml.

    For ``.txt`` maps the sidecars next to the file (``<stem>.places.json``,
    ``<stem>_markers.json``) are applied unless ``sidecars=False``.
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix == ".txt":
        fmap = read_polygon_txt(p)
        return _apply_sidecars(fmap, p) if sidecars else fmap
    if suffix in (".geojson", ".json"):
        obj, file, _ = _load_json(p)
        if isinstance(obj, dict) and obj.get("cmd") == "set_qr_pos":
            raise MapError("this is a markers file, not a map (use read_markers_json)", file=file)
        if isinstance(obj, dict) and "name" not in obj:
            obj = {**obj, "name": p.stem}
        try:
            return read_geojson(obj)
        except MapError as exc:
            raise MapError(exc.reason, file=str(p), line=exc.line) from None
    if suffix in (".yaml", ".yml"):
        return read_ros_yaml(p)
    if suffix in (".pgm", ".png"):
        raise MapError("an occupancy image needs its ROS map YAML: give the .yaml file", file=str(p))
    raise MapError(f"unknown map format {suffix or '(no suffix)'!r}: use .txt, .geojson, .json, .yaml or .yml", file=str(p))


@_guard
def load_bundled(name: str) -> FloorMap:
    """A map bundled in ``shared/data/maps`` with its places, danger zones and markers."""
    if name not in BUNDLED:
        raise MapError(f"unknown bundled map {name!r}; bundled: {', '.join(BUNDLED)}")
    path = bundled_map_path(name)
    return _apply_sidecars(read_polygon_txt(path, name=name), path)


def bundled_dir() -> Path:
    return Path(str(resources.files("shared") / "data" / "maps"))


# ---------------------------------------------------------------------- plotting
def add_polygon_patches(ax: Any, geom: Any, **kw: Any) -> None:
    """Draw every polygon of a shapely geometry (holes included) as a matplotlib patch."""
    from matplotlib.patches import PathPatch
    from matplotlib.path import Path as MplPath

    for poly in shapely.get_parts(geom):
        if poly.geom_type != "Polygon" or poly.is_empty:
            continue
        verts: list[Any] = []
        codes: list[int] = []
        for ring in (poly.exterior, *poly.interiors):
            c = np.asarray(ring.coords)
            verts.extend(c)
            codes.extend([MplPath.MOVETO] + [MplPath.LINETO] * (len(c) - 2) + [MplPath.CLOSEPOLY])
        ax.add_patch(PathPatch(MplPath(np.asarray(verts), codes), **kw))


def plot_map(
    fmap: FloorMap,
    ax: Any = None,
    *,
    labels: bool = True,
    markers: bool = True,
    title: str | None = None,
) -> Any:
    """Draw a map on a matplotlib axes (created if ``None``) and return the axes.

    Free space white, walls and obstacles grey, the rest of the extent (outside the boundary)
    light grey, danger zones red hatched, places as labelled blue dots, markers as labelled orange squares with a heading tick.
    """
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(7, 7))

    def patch(geom: Any, **kw: Any) -> None:
        add_polygon_patches(ax, geom, **kw)

    minx, miny, maxx, maxy = fmap.bounds
    if fmap.obstacles:
        ominx, ominy, omaxx, omaxy = fmap.obstacle_union.bounds
        minx, miny, maxx, maxy = min(minx, ominx), min(miny, ominy), max(maxx, omaxx), max(maxy, omaxy)
    patch(box(minx, miny, maxx, maxy), facecolor="#e4e4e4", edgecolor="none", zorder=0)  # not free
    patch(fmap.obstacle_union, facecolor="#8c8c8c", edgecolor="#555555", linewidth=0.5, zorder=1)
    patch(fmap.free_space, facecolor="white", edgecolor="#333333", linewidth=0.8, zorder=1.5)
    for d in fmap.danger_zones:
        patch(Polygon(d.ring), facecolor=(1, 0, 0, 0.15), edgecolor="red", hatch="//", linewidth=1.0, zorder=2)
        if labels:
            c = Polygon(d.ring).representative_point()
            ax.annotate(d.name, (c.x, c.y), color="red", fontsize=8, ha="center", zorder=5)
    for p in fmap.places:
        ax.plot(p.x, p.y, "o", color="tab:blue", markersize=6, zorder=4)
        if labels:
            ax.annotate(p.name, (p.x, p.y), xytext=(4, 4), textcoords="offset points", color="tab:blue", fontsize=8, zorder=5)
    if markers and fmap.markers:
        mx = np.array([m.x for m in fmap.markers])
        my = np.array([m.y for m in fmap.markers])
        th = np.array([m.theta for m in fmap.markers])
        ax.plot(mx, my, "s", color="tab:orange", markersize=4, zorder=3)
        ax.quiver(mx, my, np.cos(th), np.sin(th), color="tab:orange", scale=25, width=0.003, zorder=3)
        if labels:
            for m in fmap.markers:
                ax.annotate(str(m.id), (m.x, m.y), xytext=(3, -9), textcoords="offset points", fontsize=6,
                            color="tab:orange", zorder=5)
    pad = 0.02 * max(maxx - minx, maxy - miny)
    ax.set_xlim(minx - pad, maxx + pad)
    ax.set_ylim(miny - pad, maxy + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title if title is not None else f"{fmap.name}  (free {fmap.free_area:.1f} m²)")
    return ax

