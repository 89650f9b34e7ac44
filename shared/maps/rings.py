"""Rings as real files give them: closed only to within rounding, with repeated vertices.

CAD and MATLAB exports write a ring's closing vertex from its own computation, so it can differ
from the first vertex in the last digit (−48.695541 against −48.695540), and they repeat vertices
(zero-length edges, a closing vertex written twice). Every importer that *reads* rings (polygon
text, GeoJSON ``wall``/``obstacle``/``danger``, the danger zones of a ``.places.json`` sidecar)
passes each ring through :meth:`RingTally.clean` before :func:`shared.maps.model.validate_ring`:

- closure: a ring whose last vertex lies within ``settings.maps.ring_closure_tolerance_m``
  (default 1 mm, far below anything a walker cares about) of its first is closed exactly (the
  last vertex becomes the first). Farther apart is an error that prints both vertices at full
  precision, the gap in metres and the tolerance;
- duplicates: a vertex within the tolerance of the vertex before it is merged into it (dropped):
  zero-length edges, edges shorter than the tolerance, a closing vertex repeated twice. A ring
  left with fewer than 3 distinct corners is an error saying so.

A ring that needs none of this is returned exactly as read, so maps without such rings keep their
``content_hash``. The tally counts what was repaired; :meth:`RingTally.report` turns it into the
map's :class:`shared.maps.model.ImportReport`. ROS rings are generated, not read: they skip this.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from shared.maps.model import ImportReport, MapError
from shared.maps.sources import maps_settings

__all__ = ["RingTally", "describe_gap"]

Point = tuple[float, float]


def describe_gap(last: Point, first: Point, tolerance_m: float) -> str:
    """'its last vertex (x, y) is G m from its first (x, y), more than … = T m' at full precision."""
    gap = math.hypot(last[0] - first[0], last[1] - first[1])
    return (
        f"its last vertex ({last[0]!r}, {last[1]!r}) is {gap:.6g} m from its first ({first[0]!r}, {first[1]!r}), "
        f"more than settings.maps.ring_closure_tolerance_m = {tolerance_m:g} m"
    )


@dataclass
class RingTally:
    """Cleans the rings of one import and counts the repairs."""

    tolerance_m: float = field(default_factory=lambda: float(maps_settings().ring_closure_tolerance_m))
    rings: int = 0
    closed: int = 0
    max_gap: float = 0.0
    duplicates: int = 0
    notes: list[str] = field(default_factory=list)

    def _note(self, text: str) -> None:
        if len(self.notes) < ImportReport.MAX_NOTES:
            self.notes.append(text)

    def clean(
        self,
        points: Sequence[Point],
        *,
        what: str,
        file: str | None = None,
        line: int | None = None,
        where: str | None = None,
        hint: str = "",
    ) -> list[Point]:
        """The ring closed exactly and without repeated vertices, or MapError (see the module doc).

        ``what`` starts error messages (``"ring of the block at line 12"``); ``line`` is the line the
        error points at; ``where`` labels the notes of the report (default ``what``); ``hint`` is
        appended to the not-closed error (e.g. "(or the vertex count 9 is wrong)").
        """
        self.rings += 1
        pts = [(float(x), float(y)) for x, y in points]
        if len(pts) < 4 or not all(math.isfinite(v) for p in pts for v in p):
            return pts  # validate_ring names these problems
        tol = self.tolerance_m
        label = where or what
        first, last = pts[0], pts[-1]
        if last != first:
            gap = math.hypot(last[0] - first[0], last[1] - first[1])
            if not gap <= tol:
                raise MapError(
                    f"{what} is not closed: {describe_gap(last, first, tol)}; repeat the first vertex at the end{hint}",
                    file=file,
                    line=line,
                )
            pts[-1] = first
            self.closed += 1
            self.max_gap = max(self.max_gap, gap)
            self._note(f"{label}: closed (gap {gap:.3g} m)")
        out = [first]
        dropped = 0
        for p in pts[1:-1]:
            q = out[-1]
            if math.hypot(p[0] - q[0], p[1] - q[1]) <= tol:
                dropped += 1
            else:
                out.append(p)
        if len(out) > 1 and math.hypot(out[-1][0] - first[0], out[-1][1] - first[1]) <= tol:
            out.pop()  # the closing vertex written twice (or a vertex just before it)
            dropped += 1
        out.append(first)
        if dropped:
            self.duplicates += dropped
            self._note(f"{label}: {dropped} duplicate vertices merged")
            if len(out) < 4:
                raise MapError(
                    f"{what} has fewer than 3 distinct corners once vertices closer than "
                    f"settings.maps.ring_closure_tolerance_m = {tol:g} m are merged",
                    file=file,
                    line=line,
                )
        return out

    def report(self, source_format: str) -> ImportReport:
        return ImportReport(
            source_format=source_format, rings=self.rings, rings_closed=self.closed, max_closure_gap_m=self.max_gap,
            duplicate_vertices=self.duplicates, tolerance_m=self.tolerance_m, notes=tuple(self.notes),
        )  # fmt: skip
