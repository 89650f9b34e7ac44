"""ROS map_server maps (``.yaml`` + PGM/PNG image).

Fields: ``image`` (path relative to the YAML), ``resolution`` (m/pixel), ``origin``
``[x, y, yaw]`` (pose of the lower-left pixel corner), ``negate`` (0/1), ``occupied_thresh``,
``free_thresh``, ``mode`` (``trinary`` or ``scale``; ``raw`` is refused). Images: PGM ``P5``
(binary) and ``P2`` (ASCII), 8- or 16-bit, natively; PNG/BMP through Pillow. As in
map_server, a pixel's occupancy is ``p = (maxval − v)/maxval`` (``v/maxval`` when negated);
only ``p < free_thresh`` is free: occupied **and unknown** cells are obstacles. Obstacle
cells are merged into rectangles (row runs stacked vertically), unioned, simplified by
``settings.maps.occupancy_simplify_m`` and cut into hole-free rings; the boundary is the image
extent (``boundary_explicit=True``). The rings are generated, closed exactly: the import report
counts them and the slivers dropped, and the ring closure tolerance does not apply.
"""

from __future__ import annotations

import io
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from shapely.geometry import Polygon

from shared.maps.boundary import bbox_ring
from shared.maps.model import (
    FloorMap,
    ImportReport,
    MapError,
    Ring,
    rings_needing_full_check,
    union_disjoint_groups,
    validate_map,
    validate_ring,
)
from shared.maps.sources import MAX_PIXELS, MAX_YAML_BYTES, decode_text, guard, is_num, maps_settings, read_bytes

__all__ = ["read_ros_bytes", "read_ros_yaml"]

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
        if not is_num(v) or not math.isfinite(float(v)):
            raise MapError(f"ROS map YAML: {key!r} must be a finite number, got {str(v)[:40]!r}", file=file)
        return float(v)

    res = num("resolution")
    if res <= 0:
        raise MapError(f"ROS map YAML: 'resolution' must be > 0 m/pixel, got {res:g}", file=file)
    origin = y.get("origin")
    if not (
        isinstance(origin, list)
        and len(origin) in (2, 3)
        and all(is_num(v) and math.isfinite(float(v)) for v in origin)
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
    text = decode_text(data, file)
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
    cfg = maps_settings()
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
    boundary = ring_of(np.array(bbox_ring(0.0, 0.0, W, H)))
    candidates = [ring_of(np.asarray(poly.exterior.coords)) for poly in polys]
    suspect = set(rings_needing_full_check(tuple(candidates)))
    obstacles = []
    dropped = 0
    for i, ring in enumerate(candidates):
        if i in suspect:
            try:
                ring = validate_ring(ring, what="occupancy obstacle", file=file)
            except MapError:
                dropped += 1
                continue  # a sliver left by simplification/cutting: nothing to avoid
        obstacles.append(ring)
    meta = (
        ("format", "ros-map"),
        ("resolution", repr(res)),
        ("origin", ",".join(repr(v) for v in fields["origin"])),
        ("size_px", f"{w}x{h}"),
    )
    report = ImportReport("ros-map", rings=len(candidates), rings_dropped=dropped)  # generated rings: closed exactly
    fmap = FloorMap(name=name, boundary=boundary, obstacles=tuple(obstacles), boundary_explicit=True, meta=meta,
                    import_report=report)  # fmt: skip
    return validate_map(fmap, file=file)


def _image_path(yp: Path, fields: dict[str, Any]) -> Path:
    ip = Path(fields["image"])
    if not ip.is_absolute():
        ip = yp.parent / ip
    if not ip.is_file():
        raise MapError(f"image file {fields['image']!r} named by the YAML does not exist ({ip})", file=str(yp))
    return ip


@guard
def ros_image_path(yaml_path: str | Path) -> Path:
    """The image file a ROS map's YAML names (relative to the YAML); MapError if the YAML is bad or the file missing."""
    yp = Path(yaml_path)
    return _image_path(yp, _parse_yaml(read_bytes(yp, MAX_YAML_BYTES), str(yp)))


@guard
def read_ros_yaml(yaml_path: str | Path) -> FloorMap:
    """Read a ROS map_server map: the YAML file and the image it names (relative to it)."""
    yp = Path(yaml_path)
    fields = _parse_yaml(read_bytes(yp, MAX_YAML_BYTES), str(yp))
    ip = _image_path(yp, fields)
    image = read_bytes(ip, limit=4 * MAX_PIXELS + 4096)
    return _ros_map(fields, image, yp.stem or "ros-map", str(ip))


@guard
def read_ros_bytes(yaml_bytes: bytes, pgm_bytes: bytes, name: str = "upload") -> FloorMap:
    """Read a ROS map from uploaded bytes (the YAML's ``image`` field is not opened)."""
    if not isinstance(yaml_bytes, (bytes, bytearray)) or not isinstance(pgm_bytes, (bytes, bytearray)):
        raise MapError("read_ros_bytes needs the YAML and the image as bytes")
    fields = _parse_yaml(bytes(yaml_bytes), "<yaml>")
    return _ros_map(fields, bytes(pgm_bytes), name or "upload", "<image>")
