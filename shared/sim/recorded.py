"""Recorded people as inputs of the guidance: data sets → ``t,x,y`` track files (and a floor map).

``humanav tracks import`` writes one ``t,x,y`` CSV per person (the format ``humanav assess``,
``humanav classify-track`` and ``humanav demo --tracks`` read) from

- ``thor`` — a THÖR CSV (``time, id, x, y, speed, angle``), whose room comes as a ROS map
  (``thor3_map.yaml`` beside it in the reference kit): no map is written;
- ``eth-ucy`` — an ETH/UCY file (``frame id x y``, 2.5 Hz): open scenes without walls, so an *open
  floor* map is written beside the tracks: a rectangle around every recorded position plus a
  margin (``--margin``, default 2 m), no obstacles (GeoJSON).

Tracks shorter than ``min_length_m`` (path length) are skipped and counted. With ``split_stops_s`` > 0 a track is
cut at every stop (:func:`stops`: the person stays within ``stop_radius_m`` for at least that long) into its walks
— ``<dataset>_<id>_w<k>.csv``, each from where the person sets off to where they stop — since a person who stops at a
place and then walks on went to two destinations one after the other (THÖR's people walk between goal points and
stop at them); the standing still itself is in no walk.
:func:`wrong_goals` picks, for every track, "a destination the person did not walk to": the end of
another track at least 4 m from its own end and at least 60° off its direction (start → end), and at least 1 m
from its start (somewhere to be guided to), chosen by a seeded random draw among those (None where no track
qualifies).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from shared.common.angles import wrap

FORMATS = ("thor", "eth-ucy")


class RecordedError(ValueError):
    """A data set cannot be imported (the message names the file)."""


@dataclass(frozen=True)
class ImportResult:
    tracks: list[Path]
    skipped_short: int
    map_path: Path | None
    split_tracks: int = 0  # tracks cut into walks at their stops (``split_stops_s`` > 0)
    stops: int = 0  # the stops they were cut at (standing still at a track's start or end included)


def stops(t: np.ndarray, x: np.ndarray, y: np.ndarray, min_s: float, radius_m: float = 0.3) -> list[tuple[int, int]]:
    """The stops of a track: maximal runs of samples ``[i, j]`` (indices, inclusive) that stay within ``radius_m`` of
    the run's first sample for at least ``min_s`` seconds, in order and not overlapping."""
    out: list[tuple[int, int]] = []
    i, n = 0, len(t)
    while i < n - 1:
        d = np.hypot(x[i:] - x[i], y[i:] - y[i])
        away = np.flatnonzero(d > radius_m)
        j = i + (int(away[0]) - 1 if len(away) else n - 1 - i)
        if j > i and t[j] - t[i] >= min_s:
            out.append((i, j))
            i = j + 1
        else:
            i += 1
    return out


def walks(t: np.ndarray, x: np.ndarray, y: np.ndarray, min_stop_s: float,
          radius_m: float = 0.3) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:  # fmt: skip
    """A track cut at its :func:`stops` into walks: each from the last sample of a stop (or the track's start) to
    the first sample of the next stop (or the track's end); the samples standing still are in none."""
    return _cut(t, x, y, stops(t, x, y, min_stop_s, radius_m))


def _cut(t: np.ndarray, x: np.ndarray, y: np.ndarray,
         spans: list[tuple[int, int]]) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:  # fmt: skip
    bounds, start = [], 0
    for i, j in spans:
        bounds.append((start, i))
        start = j
    bounds.append((start, len(t) - 1))
    return [(t[a:b + 1], x[a:b + 1], y[a:b + 1]) for a, b in bounds if b > a]


def open_floor_map(name: str, xs: np.ndarray, ys: np.ndarray, margin: float = 2.0) -> Any:
    """A wall-less floor: the bounding rectangle of the points grown by ``margin`` (metres)."""
    from shared.maps.model import FloorMap, validate_map

    if not len(xs):
        raise RecordedError(f"{name}: no positions to make a floor from")
    x0, x1 = float(np.min(xs)) - margin, float(np.max(xs)) + margin
    y0, y1 = float(np.min(ys)) - margin, float(np.max(ys)) + margin
    ring = ((x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0))
    return validate_map(FloorMap(name=name, boundary=ring, boundary_explicit=True,
                                 meta=(("source", "open floor: recorded extent + margin"), ("margin_m", f"{margin:g}"))))


def import_tracks(src: str | Path, fmt: str, out_dir: str | Path, *, min_length_m: float = 4.0,
                  margin_m: float = 2.0, split_stops_s: float = 0.0, stop_radius_m: float = 0.3) -> ImportResult:  # fmt: skip
    """Write ``<out_dir>/<dataset>_<id>.csv`` per track of at least ``min_length_m`` (and, for ``eth-ucy``,
    ``<out_dir>/<dataset>_open.geojson``); with ``split_stops_s`` > 0, ``<dataset>_<id>_w<k>.csv`` per walk of at
    least ``min_length_m`` (k = 1, 2, … in the order walked) for a track with stops, the whole track's name without."""
    if split_stops_s < 0 or stop_radius_m <= 0:
        raise RecordedError(f"a stop is at least split_stops_s >= 0 s within stop_radius_m > 0 m (got {split_stops_s:g} s, "
                            f"{stop_radius_m:g} m)")
    from shared.behaviour.pedestrians import (
        PedestrianDataError,
        Track,
        read_thor_tracks,
        read_tracks,
        track_length,
    )
    from shared.behaviour.tracks import write_track_csv
    from shared.maps.geojson import write_geojson

    if fmt not in FORMATS:
        raise RecordedError(f"unknown track format {fmt!r}; known: {', '.join(FORMATS)}")
    try:
        tracks = read_thor_tracks(src) if fmt == "thor" else read_tracks(src)
    except PedestrianDataError as exc:
        raise RecordedError(str(exc)) from exc
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    short = split = n_stops = 0
    for tr in tracks:
        spans = stops(tr.t, tr.x, tr.y, split_stops_s, stop_radius_m) if split_stops_s > 0 and len(tr) > 1 else []
        n = len(spans)
        pieces = _cut(tr.t, tr.x, tr.y, spans) if n else [(tr.t, tr.x, tr.y)]
        split, n_stops = split + (n > 0), n_stops + n
        for k, (t, x, y) in enumerate(pieces):
            if len(t) < 2 or track_length(Track(tr.dataset, tr.pid, t, x, y)) < min_length_m:
                short += 1
                continue
            name = f"{tr.dataset}_{tr.pid}" + (f"_w{k + 1}" if n else "")
            written.append(write_track_csv(out / f"{name}.csv", t, x, y))
    map_path = None
    if fmt == "eth-ucy" and tracks:
        xs = np.concatenate([tr.x for tr in tracks])
        ys = np.concatenate([tr.y for tr in tracks])
        stem = tracks[0].dataset
        map_path = write_geojson(open_floor_map(f"{stem}_open", xs, ys, margin_m), out / f"{stem}_open.geojson")
    return ImportResult(written, short, map_path, split, n_stops)


def _direction(a: tuple[float, float], b: tuple[float, float]) -> float:
    return math.atan2(b[1] - a[1], b[0] - a[0])


def wrong_goals(tracks: Sequence[Any], *, min_distance_m: float = 4.0, min_angle_rad: float = math.radians(60.0),
                min_start_m: float = 1.0, seed: int = 0) -> list[tuple[float, float] | None]:  # fmt: skip
    """Per track (anything with ``start`` and ``end``), the end of another track ≥ ``min_distance_m`` from its
    own end and ≥ ``min_angle_rad`` off its direction (start → end) — and ≥ ``min_start_m`` from its start, a
    destination to be guided to — drawn at random (seeded); None if none."""
    rng = np.random.default_rng(seed)
    out: list[tuple[float, float] | None] = []
    for tr in tracks:
        own = _direction(tr.start, tr.end)
        cands = [o.end for o in tracks if o is not tr
                 and math.hypot(o.end[0] - tr.end[0], o.end[1] - tr.end[1]) >= min_distance_m
                 and math.hypot(o.end[0] - tr.start[0], o.end[1] - tr.start[1]) >= min_start_m
                 and abs(wrap(_direction(tr.start, o.end) - own)) >= min_angle_rad]  # fmt: skip
        out.append(cands[int(rng.integers(len(cands)))] if cands else None)
    return out
