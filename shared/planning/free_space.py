"""Free-space checks for paths and roadmaps: is a point inside, is a segment visible, in the free
space of a :class:`~shared.maps.model.FloorMap` shrunk by a clearance (exact, vectorised with a
``shapely.STRtree`` of the inflated boundary's segments); one cached checker per (map, clearance).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import shapely

from shared.maps.model import FloorMap


def _rings(geom: Any) -> list[np.ndarray]:
    out: list[np.ndarray] = []
    for poly in getattr(geom, "geoms", [geom]):
        if poly.is_empty:
            continue
        out.append(np.asarray(poly.exterior.coords))
        out.extend(np.asarray(r.coords) for r in poly.interiors)
    return out


class FreeSpaceChecker:
    """Fast vectorised inside / segment-visibility tests against one free-space geometry."""

    def __init__(self, geom: Any) -> None:
        self.geom = geom
        shapely.prepare(geom)
        segs = [np.stack([r[:-1], r[1:]], axis=1) for r in _rings(geom) if len(r) >= 2]
        self.segments = np.concatenate(segs) if segs else np.zeros((0, 2, 2))
        self._lines = shapely.linestrings(self.segments) if len(self.segments) else np.array([], dtype=object)
        self.tree = shapely.STRtree(self._lines)

    def __getstate__(self) -> dict[str, Any]:
        return {"geom": self.geom}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["geom"])  # type: ignore[misc]

    def inside(self, x: Any, y: Any) -> np.ndarray:
        return shapely.contains_xy(self.geom, np.asarray(x, float), np.asarray(y, float))

    def segments_clear(self, p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
        """For segment arrays (M,2),(M,2): True where the segment crosses no boundary.

        Combined with both endpoints :meth:`inside`, True means the segment lies in the space.
        """
        p0 = np.atleast_2d(np.asarray(p0, float))
        p1 = np.atleast_2d(np.asarray(p1, float))
        m = len(p0)
        ok = np.ones(m, dtype=bool)
        if m == 0 or len(self.segments) == 0:
            return ok
        lines = shapely.linestrings(np.stack([p0, p1], axis=1))
        hit = self.tree.query(lines, predicate="intersects")
        ok[hit[0]] = False
        return ok

    def visible(self, p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
        """Segments entirely inside the space (both endpoints inside, no boundary crossing)."""
        p0 = np.atleast_2d(np.asarray(p0, float))
        p1 = np.atleast_2d(np.asarray(p1, float))
        ins = self.inside(p0[:, 0], p0[:, 1]) & self.inside(p1[:, 0], p1[:, 1])
        out = np.zeros(len(p0), dtype=bool)
        if ins.any():
            out[ins] = self.segments_clear(p0[ins], p1[ins])
        return out

    def distance(self, pts: np.ndarray, max_distance: float | None = None) -> np.ndarray:
        """Distance of each point to the space's boundary (inf if there is no boundary, or
        none within ``max_distance``)."""
        pts = np.atleast_2d(np.asarray(pts, float))
        if len(self.segments) == 0 or len(pts) == 0:
            return np.full(len(pts), np.inf)
        idx, dist = self.tree.query_nearest(
            shapely.points(pts), max_distance=max_distance, return_distance=True, all_matches=False
        )
        out = np.full(len(pts), np.inf)
        np.minimum.at(out, idx[0], dist)
        return out


_CHECKERS: dict[tuple[str, float], FreeSpaceChecker] = {}


def clear_checker_cache() -> None:
    """Forget the cached checkers (benchmarks that time the free-space inflation)."""
    _CHECKERS.clear()


def free_space_checker(fmap: FloorMap, clearance: float) -> FreeSpaceChecker:
    """Cached :class:`FreeSpaceChecker` of ``fmap`` shrunk by ``clearance`` metres."""
    key = (fmap.content_hash(), round(float(clearance), 9))
    chk = _CHECKERS.get(key)
    if chk is None:
        if len(_CHECKERS) > 64:
            _CHECKERS.clear()
        chk = FreeSpaceChecker(fmap.inflated_free_space(clearance))
        _CHECKERS[key] = chk
    return chk
