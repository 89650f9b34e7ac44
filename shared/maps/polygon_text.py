"""Polygon text (``.txt``, the reference maps).

Repeated blocks: a line with a vertex count ``N`` (a positive integer), then ``N`` lines
``x y`` (whitespace separated, metres). Each block is one closed obstacle polygon: its last
vertex repeats the first (to within ``settings.maps.ring_closure_tolerance_m``, default 1 mm: such a
ring is closed exactly, and repeated vertices are merged; see :mod:`shared.maps.rings` and the map's
``import_report``). Blank lines are ignored, ``#`` starts a comment. A ring may touch
itself (the zero-width "keyhole" slit that turns a wall outline into one ring, as in
``square.txt`` / ``void.txt``) but its edges may not cross.

The files have no explicit outer boundary, so the importer derives one
(:func:`shared.maps.boundary.derive_boundary`). ``boundary_explicit`` is ``False``; the obstacles are
kept exactly as in the file. :func:`shared.maps.loading.read_map` and
:func:`shared.maps.loading.load_bundled` additionally read a sidecar ``<stem>.places.json`` next to
the map (:mod:`shared.maps.sidecars`).
"""

from __future__ import annotations

import math
import re
from pathlib import Path

from shared.maps.boundary import derive_boundary
from shared.maps.model import FloorMap, MapError, Ring, validate_map, validate_ring
from shared.maps.rings import RingTally
from shared.maps.sources import guard, maps_settings, text_source

__all__ = ["read_polygon_txt"]

_INT_RE = re.compile(r"^[+-]?\d+$")


def _repeated_closing_vertex(toks: list[str], ring: Ring, tol: float) -> bool:
    try:
        x, y = float(toks[0]), float(toks[1])
    except ValueError:
        return False
    return math.hypot(x - ring[-1][0], y - ring[-1][1]) <= tol


def _parse_polygon_text(text: str, file: str | None, tally: RingTally) -> list[Ring]:
    cfg = maps_settings()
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
                if len(toks) == 2 and rings and _repeated_closing_vertex(toks, rings[-1], tally.tolerance_m):
                    raise MapError(
                        f"expected a vertex count (one integer), found the closing vertex {s[:60]!r} of the block at "
                        f"line {block_line} again: the file repeats it, but the block's count {count} does not "
                        "include the repeat; delete this line or count it in (a repeated vertex is merged)",
                        file=file,
                        line=lineno,
                    )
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
            pts = tally.clean(
                pts, what=f"ring of the block at line {block_line}", file=file, line=lineno,
                where=f"line {block_line}", hint=f" (or the vertex count {count} is wrong)",
            )  # fmt: skip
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


@guard
def read_polygon_txt(path_or_text: str | Path | bytes, name: str | None = None) -> FloorMap:
    """Read the polygon text format. A ``Path`` (or a str naming a file) is read from disk;
    other strings and bytes are the content itself."""
    text, file, default = text_source(path_or_text)
    tally = RingTally()
    rings = _parse_polygon_text(text, file, tally)
    boundary = derive_boundary(rings, file=file)
    fmap = FloorMap(
        name=name or default, boundary=boundary, obstacles=tuple(rings), boundary_explicit=False,
        import_report=tally.report("polygon-text"),
    )  # fmt: skip
    return validate_map(fmap, file=file)
