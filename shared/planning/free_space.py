"""Free-space checks for paths and roadmaps: is a point inside, is a segment visible, in the free
space of a :class:`~shared.maps.model.FloorMap` shrunk by a clearance (exact, vectorised with a
``shapely.STRtree`` of the inflated boundary's segments); one cached checker per (map, clearance).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import shapely

from shared.maps.model import FloorMap

#: boundaries with at most this many segments are tested densely in numpy (exact filtered predicates)
_DENSE_MAX_SEGMENTS = 64
#: ... and only in batches of at least this many query segments (below it GEOS' per-call cost is lower)
_DENSE_MIN_QUERIES = 32
#: relative error bound of a float orientation determinant (Shewchuk's ccwerrboundA ≈ 3.3e-16, with margin):
#: |det| above it × (|left| + |right|) has the exact sign; anything closer goes to GEOS
_ORIENT_ERR = 1e-15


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
        self._dense: tuple[np.ndarray, ...] | None = None
        if 0 < len(self.segments) <= _DENSE_MAX_SEGMENTS:
            a, b = self.segments[:, 0], self.segments[:, 1]
            self._dense = (a[:, 0][None], a[:, 1][None], (b[:, 0] - a[:, 0])[None], (b[:, 1] - a[:, 1])[None],
                           b[:, 0][None], b[:, 1][None])

    def __getstate__(self) -> dict[str, Any]:
        return {"geom": self.geom}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["geom"])  # type: ignore[misc]

    def inside(self, x: Any, y: Any) -> np.ndarray:
        return shapely.contains_xy(self.geom, np.asarray(x, float), np.asarray(y, float))

    def segments_clear(self, p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
        """For segment arrays (M,2),(M,2): True where the segment crosses no boundary.

        Combined with both endpoints :meth:`inside`, True means the segment lies in the space.
        Exact: small boundaries are tested densely with filtered orientation predicates and only the
        segments whose answer a float determinant cannot decide go to GEOS (same answers, faster).
        """
        p0 = np.atleast_2d(np.asarray(p0, float))
        p1 = np.atleast_2d(np.asarray(p1, float))
        m = len(p0)
        if m == 0 or len(self.segments) == 0:
            return np.ones(m, dtype=bool)
        if self._dense is None or m < _DENSE_MIN_QUERIES:
            return self._geos_clear(p0, p1)
        hit, unsure = self._dense_hits(p0, p1)
        ok = ~hit
        if unsure.any():
            ok[unsure] = self._geos_clear(p0[unsure], p1[unsure])
        return ok

    def _geos_clear(self, p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
        ok = np.ones(len(p0), dtype=bool)
        lines = shapely.linestrings(np.stack([p0, p1], axis=1))
        hit = self.tree.query(lines, predicate="intersects")
        ok[hit[0]] = False
        return ok

    def _dense_hits(self, p0: np.ndarray, p1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(certainly crosses a boundary segment, undecided) per query segment: the four orientation
        determinants of every (query, boundary) pair, each trusted only above its error bound."""
        assert self._dense is not None
        ax, ay, vx, vy, bx, by = self._dense
        x0, y0, x1, y1 = p0[:, :1], p0[:, 1:], p1[:, :1], p1[:, 1:]
        ux, uy = x1 - x0, y1 - y0
        dets = []
        unsure = None
        for left, right in ((ux * (ay - y0), uy * (ax - x0)), (ux * (by - y0), uy * (bx - x0)),
                            (vx * (y0 - ay), vy * (x0 - ax)), (vx * (y1 - ay), vy * (x1 - ax))):
            d = left - right
            u = np.abs(d) <= _ORIENT_ERR * (np.abs(left) + np.abs(right))
            unsure = u if unsure is None else unsure | u
            dets.append(d > 0)
        cross = (dets[0] != dets[1]) & (dets[2] != dets[3])
        assert unsure is not None
        hit = (cross & ~unsure).any(axis=1)
        return hit, unsure.any(axis=1) & ~hit

    def visible(self, p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
        """Segments entirely inside the space (both endpoints inside, no boundary crossing)."""
        p0 = np.atleast_2d(np.asarray(p0, float))
        p1 = np.atleast_2d(np.asarray(p1, float))
        m = len(p0)
        both = self.inside(np.concatenate([p0[:, 0], p1[:, 0]]), np.concatenate([p0[:, 1], p1[:, 1]]))
        ins = both[:m] & both[m:]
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
