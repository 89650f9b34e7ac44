"""The derived outer boundary of a map whose file has none (polygon text, GeoJSON without a wall).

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
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import shapely
from shapely.geometry import Polygon, box
from shapely.ops import unary_union

from shared.maps.model import MapError, Ring, ring_polygon
from shared.maps.sources import maps_settings

__all__ = ["bbox_ring", "derive_boundary"]


def bbox_ring(minx: float, miny: float, maxx: float, maxy: float) -> Ring:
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
    limit = maps_settings().max_extent_m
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
