"""Markers, places and danger zones beside a map: the markers JSON, the ``.places.json`` sidecar,
and the ``with_*`` editors.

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
without ``markers`` a ``<stem>_markers.json`` beside the map is attached with zero offset. Danger-zone
rings get the same closure tolerance as the map's own rings (:mod:`shared.maps.rings`); their repairs
are added to the map's ``import_report``.
The bundled ``povo2Atrium`` danger zone ("stairs") is illustrative, not surveyed.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from shared.maps.model import DangerZone, FloorMap, MapError, Marker, Place, validate_map, validate_ring
from shared.maps.rings import RingTally
from shared.maps.sources import guard, is_num, load_json, position

__all__ = ["apply_sidecars", "read_markers_json", "with_danger_zones", "with_markers", "with_places"]


@guard
def read_markers_json(path_or_obj: str | Path | bytes | Mapping[str, Any] | list[Any]) -> tuple[Marker, ...]:
    """Read ``{"cmd": "set_qr_pos", "value": [{"id", "theta", "x", "y"}, ...]}`` (or the bare list)."""
    obj, file, _ = load_json(path_or_obj)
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
            if not is_num(v) or not math.isfinite(float(v)):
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
    if not isinstance(name, str) or not is_num(x) or not is_num(y):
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


def apply_sidecars(fmap: FloorMap, map_path: Path) -> FloorMap:
    stem = map_path.name[: -len(map_path.suffix)] if map_path.suffix else map_path.name
    side = map_path.with_name(f"{stem}.places.json")
    markers_spec: Any = None
    if side.is_file():
        obj, file, _ = load_json(side)
        if not isinstance(obj, dict):
            raise MapError("sidecar must be an object with places / danger_zones / markers", file=file)
        places = obj.get("places", [])
        zones = obj.get("danger_zones", [])
        if not isinstance(places, list) or not isinstance(zones, list):
            raise MapError("sidecar 'places' and 'danger_zones' must be lists", file=file)
        try:
            dz = []
            tally = RingTally()
            for z in zones:
                if not isinstance(z, dict) or not isinstance(z.get("ring"), list):
                    raise MapError("a danger zone needs 'name' and 'ring' [[x, y], ...]")
                label = f"danger zone {z.get('name')!r}"
                ring = tally.clean([position(p, label, file) for p in z["ring"]], what=f"{label}: ring", where=label)
                dz.append(DangerZone(str(z.get("name", "")), validate_ring(ring, what="danger zone", file=file)))
            report = fmap.import_report.merged(tally.report("sidecar")) if fmap.import_report is not None else None
            fmap = dataclasses.replace(
                fmap, places=fmap.places + tuple(_as_place(p) for p in places), danger_zones=fmap.danger_zones + tuple(dz),
                import_report=report,
            )  # fmt: skip
        except MapError as exc:
            raise MapError(exc.reason, file=file) from None
        markers_spec = obj.get("markers")
    if markers_spec is not None:
        if not isinstance(markers_spec, dict) or not isinstance(markers_spec.get("file"), str):
            raise MapError("sidecar 'markers' must be {'file': ..., 'offset': [dx, dy]}", file=str(side))
        off = markers_spec.get("offset", [0.0, 0.0])
        if not (isinstance(off, list) and len(off) == 2 and all(is_num(v) for v in off)):
            raise MapError("sidecar markers 'offset' must be [dx, dy]", file=str(side))
        mfile = map_path.with_name(markers_spec["file"])
        fmap = with_markers(fmap, read_markers_json(mfile), offset=(off[0], off[1]))
    else:
        mfile = map_path.with_name(f"{stem}_markers.json")
        if mfile.is_file():
            fmap = with_markers(fmap, read_markers_json(mfile))
    return validate_map(fmap, file=str(map_path))
