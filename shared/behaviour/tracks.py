"""Recorded tracks: a ``t,x,y`` CSV file → arrays, and a track through the live classifier.

A track file is UTF-8 CSV with the header ``t,x,y`` (seconds, metres; case and spaces in the
header are ignored, a BOM is allowed), then one pose per row with strictly increasing ``t``;
blank lines are skipped. :func:`read_track_csv` returns the three columns as float arrays or
raises :class:`TrackError` naming the file and, where there is one, the line.

:func:`classify_track` runs a track through exactly what the online stack runs: a fresh
:class:`~shared.behaviour.reconstruction.PathReconstructor` and the classifier on each window
it completes (``humanav classify-track`` prints the result).
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

import numpy as np

from shared.behaviour.reconstruction import PathReconstructor

HEADER = ("t", "x", "y")


class TrackError(ValueError):
    """A track file cannot be used: ``file``, ``line`` (1-based, or None for the whole file), ``reason``.

    ``str()`` is ``"file:line: reason"`` (``"file: reason"`` without a line)."""

    def __init__(self, file: str | Path, line: int | None, reason: str) -> None:
        self.file = str(file)
        self.line = line
        self.reason = reason
        super().__init__(f"{self.file}:{line}: {reason}" if line is not None else f"{self.file}: {reason}")


def read_track_csv(path: str | Path, *, min_points: int = 2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The columns ``t, x, y`` (float64 arrays) of a track file; at least ``min_points`` poses.
    (:func:`read_track_lines` also gives each pose's line number.)

    Raises :class:`TrackError` for a missing/unreadable/non-UTF-8 file, no ``t,x,y`` header, a row
    without exactly 3 values, a value that is not a finite number, a time that does not increase,
    or fewer than ``min_points`` poses."""
    t, x, y, _ = read_track_lines(path, min_points=min_points)
    return t, x, y


def read_track_lines(path: str | Path, *, min_points: int = 2) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`read_track_csv` and the file line number (1-based) of every pose."""
    p = Path(path)
    if not p.is_file():
        raise TrackError(path, None, "no such file")
    lines: list[int] = []
    t: list[float] = []
    x: list[float] = []
    y: list[float] = []
    try:
        fh = p.open(encoding="utf-8-sig", newline="")
    except OSError as exc:
        raise TrackError(path, None, f"cannot open ({exc})") from exc
    with fh:
        reader = csv.reader(fh)
        try:
            header = next(reader, None)
            if header is None:
                raise TrackError(path, 1, "empty file; expected a header 't,x,y'")
            if tuple(h.strip().lower() for h in header) != HEADER:
                raise TrackError(path, 1, f"header must be 't,x,y', got {','.join(header)!r}")
            for row in reader:
                ln = reader.line_num
                if not row or all(not c.strip() for c in row):
                    continue
                if len(row) != 3:
                    raise TrackError(path, ln, f"expected 3 values t,x,y, got {len(row)}")
                try:
                    vals = [float(c) for c in row]
                except ValueError:
                    raise TrackError(path, ln, f"not a number in {','.join(row)!r}") from None
                if not all(math.isfinite(v) for v in vals):
                    raise TrackError(path, ln, f"non-finite value in {','.join(row)!r}")
                if t and vals[0] <= t[-1]:
                    raise TrackError(path, ln, f"time {vals[0]} does not increase (previous {t[-1]})")
                t.append(vals[0])
                x.append(vals[1])
                y.append(vals[2])
                lines.append(ln)
        except UnicodeDecodeError as exc:
            raise TrackError(path, None, f"not a UTF-8 text file ({exc})") from exc
        except csv.Error as exc:
            raise TrackError(path, reader.line_num, f"malformed CSV ({exc})") from exc
        if len(t) < min_points:
            raise TrackError(path, reader.line_num, f"{len(t)} pose(s); a track needs at least {min_points}")
    return np.asarray(t, dtype=float), np.asarray(x, dtype=float), np.asarray(y, dtype=float), np.asarray(lines, np.int64)


def write_track_csv(path: str | Path, t: Any, x: Any, y: Any) -> Path:
    """Write a ``t,x,y`` track file (atomically); times must increase strictly."""
    from shared.common.files import atomic_write_text

    t, x, y = (np.asarray(v, dtype=float) for v in (t, x, y))
    if not (len(t) == len(x) == len(y)):
        raise TrackError(path, None, f"t, x, y differ in length ({len(t)}, {len(x)}, {len(y)})")
    if len(t) > 1 and np.any(np.diff(t) <= 0):
        raise TrackError(path, None, "time does not increase")
    rows = "".join(f"{a:.3f},{b:.4f},{c:.4f}\n" for a, b, c in zip(t, x, y, strict=True))
    p = Path(path)
    atomic_write_text(p, "t,x,y\n" + rows)
    return p


def classify_track(clf: Any, t: Any, x: Any, y: Any) -> list[dict[str, float]]:
    """Live reconstruction + classifier on one track: one entry per window (x, y = its last sample)
    with its time ``t``, arc length ``s`` and class probabilities ``p_left``, ``p_right``, ``p_straight``."""
    rec = PathReconstructor(n=clf.n, ds=clf.ds)
    out: list[dict[str, float]] = []
    for ti, xi, yi in zip(t, x, y, strict=True):
        w = rec.push(float(ti), float(xi), float(yi))
        if w is None:
            continue
        p, _ = clf.classify_one(w.features)
        out.append({"t": w.t, "s": round(w.s, 6), "x": round(w.x, 6), "y": round(w.y, 6),
                    "p_left": float(p[0]), "p_right": float(p[1]), "p_straight": float(p[2])})
    return out
