"""Real people: ETH/UCY pedestrian tracks through the live reconstruction + classifier.

Files are tab-separated ``frame pedestrian_id x y`` (metres), one row every 10 frames =
0.4 s (2.5 Hz, 25 fps video). Each pedestrian's rows become a track (t = frame / 25 s),
cut into segments wherever the live reconstructor would restart (a jump longer than
``max_gap_m`` or a pause longer than ``max_dt_s``).

Every segment runs through exactly what ``humanav classify-track`` runs: a fresh
:class:`~shared.behaviour.reconstruction.PathReconstructor`, one window per pose that completes one,
the classifier on those windows. The reference label of a window comes from the *raw*
track only: the kept raw points (the same 5 cm thinning) as a polyline parametrised by arc
length — the reconstructor's samples sit at the same arc lengths — and the heading change
Δθ_raw = θ_raw(s_last) − θ_raw(s_first) between the raw chord directions at the window's
first and last sample, each chord spanning ±``half_chord_m`` (default: half the smoothing
span) of the raw polyline. Δθ_raw is labelled with the geometric protocol's thresholds;
windows that are ambiguous on the raw track are not scored (counted). Agreement = fraction
of scored windows whose predicted class equals the raw geometric label.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from shared.behaviour.labels import AMBIGUOUS, class_counts, labels_from_heading_change
from shared.behaviour.reconstruction import PathReconstructor, Window
from shared.behaviour.windows import CLASSES
from shared.common.angles import wrap_array

FPS = 25.0


class PedestrianDataError(ValueError):
    """A pedestrian file is missing or malformed (message names file and line)."""


@dataclass(frozen=True)
class Track:
    dataset: str
    pid: int
    t: np.ndarray
    x: np.ndarray
    y: np.ndarray

    def __len__(self) -> int:
        return len(self.t)


def default_root() -> Path:
    from shared.settings import REPO_ROOT

    return REPO_ROOT.parent / "shared" / "data" / "pedestrians" / "eth_ucy"


def thor3_root() -> Path:
    """The THÖR experiment-3 room of the reference kit (map + tracks), beside the checkout."""
    from shared.settings import REPO_ROOT

    return REPO_ROOT.parent / "shared" / "data" / "pedestrians" / "thor3"


def read_thor_tracks(path: str | Path) -> list[Track]:
    """A THÖR CSV (CLiFF-LHMP pre-processing: no header, ``time_s, person_id, x_m, y_m, speed_mps,
    motion_angle_rad``, 2.5 Hz) → one track per person, rows by time; a row repeating its person's
    previous time is dropped (the pre-processed files have a few)."""
    p = _existing(path)
    rows = _rows(p, lambda line: line.strip().split(","), lambda n: n >= 4,
                 lambda n: f"expected 'time,id,x,y[,speed,angle]', got {n} values")
    return _by_person(p, rows, time_scale=1.0, drop_repeated=True)


def _existing(path: str | Path) -> Path:
    p = Path(path)
    if not p.is_file():
        raise PedestrianDataError(f"{p}: no such file")
    return p


def _rows(p: Path, split: Any, ok: Any, expected: Any) -> list[tuple[float, int, float, float]]:
    """(time, id, x, y) of every non-blank line (``split`` → fields, ``ok(n)`` → enough of them, else
    ``expected(n)`` says what was wanted); a bad line is an error naming file and line."""
    rows: list[tuple[float, int, float, float]] = []
    with p.open(encoding="utf-8") as fh:
        for ln, line in enumerate(fh, 1):
            if not line.strip():
                continue
            parts = split(line)
            if not ok(len(parts)):
                raise PedestrianDataError(f"{p}:{ln}: {expected(len(parts))}")
            try:
                ts, pid, x, y = float(parts[0]), int(float(parts[1])), float(parts[2]), float(parts[3])
            except ValueError as exc:
                raise PedestrianDataError(f"{p}:{ln}: not a number ({exc})") from exc
            if not all(math.isfinite(v) for v in (ts, x, y)):
                raise PedestrianDataError(f"{p}:{ln}: non-finite value")
            rows.append((ts, pid, x, y))
    return rows


def _by_person(p: Path, rows: list[tuple[float, int, float, float]], *, time_scale: float,
               drop_repeated: bool) -> list[Track]:
    """One track per person id, rows sorted by time (× ``time_scale`` → s); ``drop_repeated``: a row repeating its
    person's previous time is dropped."""
    if not rows:
        return []
    a = np.array(rows, dtype=np.float64)
    a = a[np.lexsort((a[:, 0], a[:, 1]))]
    ids = a[:, 1].astype(np.int64)
    out: list[Track] = []
    for chunk in np.split(a, np.flatnonzero(np.diff(ids)) + 1):
        c = chunk[np.concatenate([[True], np.diff(chunk[:, 0]) > 0])] if drop_repeated else chunk
        t = c[:, 0].copy() if time_scale == 1.0 else c[:, 0] / time_scale
        out.append(Track(p.stem, int(c[0, 1]), t, c[:, 2].copy(), c[:, 3].copy()))
    return out


def track_length(tr: Track) -> float:
    """Path length (m) of a track."""
    return float(np.hypot(np.diff(tr.x), np.diff(tr.y)).sum()) if len(tr) > 1 else 0.0


def dataset_files(root: str | Path | None = None) -> list[Path]:
    r = Path(root) if root is not None else default_root()
    if not r.is_dir():
        raise PedestrianDataError(f"no pedestrian data directory {r} (expected ../shared/data/pedestrians/eth_ucy)")
    files = sorted(p for p in r.glob("*.txt") if not p.name.startswith("LICENSE"))
    if not files:
        raise PedestrianDataError(f"no *.txt track files in {r}")
    return files


def read_tracks(path: str | Path) -> list[Track]:
    """One file → tracks (one per pedestrian id, rows sorted by frame)."""
    p = _existing(path)
    rows = _rows(p, lambda line: line.split(), lambda n: n == 4,
                 lambda n: f"expected 4 columns 'frame id x y', got {n}")
    return _by_person(p, rows, time_scale=FPS, drop_repeated=False)


def segments(track: Track, max_gap: float, max_dt: float) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Split where the reconstructor would restart (jump > max_gap m or pause > max_dt s)."""
    t, x, y = track.t, track.x, track.y
    if len(t) == 0:
        return []
    step = np.hypot(np.diff(x), np.diff(y))
    br = np.flatnonzero((step > max_gap) | (np.diff(t) > max_dt)) + 1
    bounds = np.concatenate([[0], br, [len(t)]])
    return [(t[a:b], x[a:b], y[a:b]) for a, b in zip(bounds[:-1], bounds[1:], strict=False) if b > a]


def thin(x: np.ndarray, y: np.ndarray, min_step: float) -> np.ndarray:
    """Indices of the points the reconstructor keeps (≥ min_step from the last kept one)."""
    keep = [0]
    lx, ly = x[0], y[0]
    for i in range(1, len(x)):
        if math.hypot(x[i] - lx, y[i] - ly) >= min_step:
            keep.append(i)
            lx, ly = x[i], y[i]
    return np.array(keep, dtype=np.int64)


class RawPolyline:
    """Linear interpolation of kept raw points by arc length."""

    def __init__(self, x: np.ndarray, y: np.ndarray) -> None:
        self.x, self.y = x, y
        self.s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])

    def at(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s = np.clip(s, 0.0, self.s[-1])
        return np.interp(s, self.s, self.x), np.interp(s, self.s, self.y)

    def heading(self, s: np.ndarray, half: float) -> np.ndarray:
        xa, ya = self.at(np.asarray(s) - half)
        xb, yb = self.at(np.asarray(s) + half)
        return np.arctan2(yb - ya, xb - xa)


def raw_heading_change(poly: RawPolyline, s0: np.ndarray, s1: np.ndarray, half: float) -> np.ndarray:
    d = poly.heading(s1, half) - poly.heading(s0, half)
    return wrap_array(d)


def track_windows(
    t: np.ndarray, x: np.ndarray, y: np.ndarray, rec: PathReconstructor
) -> list[Window]:
    """classify-track's reconstruction: a fresh path, one window per pose that completes one."""
    rec.reset()
    out = []
    for ti, xi, yi in zip(t, x, y, strict=False):
        w = rec.push(ti, xi, yi)
        if w is not None:
            out.append(w)
    return out


def evaluate_file(
    path: str | Path,
    clf: Any,
    *,
    rec: PathReconstructor | None = None,
    half_chord: float | None = None,
    turn_threshold: float | None = None,
    straight_threshold: float | None = None,
) -> dict[str, Any]:
    """Agreement of the classifier with raw-track geometric labels on one dataset file."""
    rec = rec or PathReconstructor(n=clf.n, ds=clf.ds)
    half = rec.smooth_span / 2 if half_chord is None else half_chord
    feats: list[np.ndarray] = []
    dth: list[float] = []
    tracks = read_tracks(path)
    n_seg = 0
    for tr in tracks:
        for t, x, y in segments(tr, rec.max_gap, rec.max_dt):
            ws = track_windows(t, x, y, rec)
            if not ws:
                continue
            n_seg += 1
            k = thin(x, y, rec.min_step)
            poly = RawPolyline(x[k], y[k])
            s1 = np.array([w.s for w in ws])
            s0 = np.array([w.start_s for w in ws])
            dth.extend(raw_heading_change(poly, s0, s1, half).tolist())
            feats.extend(w.features for w in ws)
    raw = labels_from_heading_change(np.array(dth), turn_threshold, straight_threshold)
    if feats:
        pred = clf.predict(np.stack(feats))
    else:
        pred = np.zeros(0, dtype=np.int64)
    scored = raw != AMBIGUOUS
    agree = float(np.mean(pred[scored] == raw[scored])) if scored.any() else float("nan")
    cm = np.zeros((3, 3), dtype=np.int64)
    np.add.at(cm, (raw[scored], pred[scored]), 1)
    per_class = {c: (float(cm[i, i] / cm[i].sum()) if cm[i].sum() else float("nan")) for i, c in enumerate(CLASSES)}
    return {
        "dataset": Path(path).stem,
        "tracks": len(tracks),
        "segments": n_seg,
        "windows": int(len(raw)),
        "scored": int(scored.sum()),
        "agreement": agree,
        "agreement_per_class": per_class,
        "raw_counts": class_counts(raw),
        "pred_counts": {c: int(np.sum(pred == i)) for i, c in enumerate(CLASSES)},
        "confusion": cm.tolist(),
    }


def evaluate_all(clf: Any, root: str | Path | None = None, progress: bool = False, **kw: Any) -> dict[str, Any]:
    """Every dataset file under ``root``; ``overall`` pools the scored windows of all files."""
    files = dataset_files(root)
    it: Any = files
    if progress:
        import sys

        from tqdm import tqdm

        it = tqdm(files, unit="file", file=sys.stderr, disable=not sys.stderr.isatty())
    per = [evaluate_file(f, clf, **kw) for f in it]
    cm = np.sum([np.array(r["confusion"]) for r in per], axis=0)
    scored = int(cm.sum())
    return {
        "datasets": {r["dataset"]: r for r in per},
        "overall": {
            "windows": int(sum(r["windows"] for r in per)),
            "scored": scored,
            "agreement": float(np.trace(cm) / scored) if scored else float("nan"),
            "confusion": cm.tolist(),
            "agreement_per_class": {
                c: (float(cm[i, i] / cm[i].sum()) if cm[i].sum() else float("nan")) for i, c in enumerate(CLASSES)
            },
        },
    }
