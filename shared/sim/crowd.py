"""The simulated world's other people: scripted walkers that cross the person's path, and real tracks replayed.

A scenario's ``pedestrians`` (:class:`shared.settings.PedestrianSpec`) become a :class:`Crowd` by
:func:`build_crowd`; ``crowd.states(t)`` gives the people present at time ``t`` (seconds after the person
started walking) as :class:`PedState` (position, velocity, radius). They do not react to the walker (the
worst case for it: nobody makes way).

- **scripted** — walks straight at ``speed_mps`` through a crossing point: ``at`` ([x, y]) or the point
  ``route_s_m`` along the person's own path (moved ``lateral_m`` to its left), passing it at ``t_s``. Its
  direction is ``heading_rad`` or, when that is None, across the person's path, coming from ``side``. It
  walks ``length_m`` (centred on the crossing point) or, by default, from wall to wall; it is present only while
  it walks (it steps out of a
  door or a side corridor and leaves by another).
- **recorded** — a real person's track (THÖR3 ``thor3``, ``eth_ucy/<scene>``, or a file path: ``.csv`` in the
  THÖR3 layout ``time_s, person_id, x_m, y_m, …``, ``.txt`` in the ETH/UCY layout ``frame id x y``) moved
  rigidly so that the middle of its walk (by arc length) lies on the crossing point at ``t_s``, heading the
  way a scripted one would (the track's own curves and speed changes are kept), and cut to the stretch that
  stays inside the map's free space; linear between its 2.5 Hz samples. ``track`` picks the person id,
  else the scenario seed picks one of the dataset's tracks that walk at least 6 m at 0.5–1.8 m/s.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from shared.guidance.detour import WallCheck


class CrowdError(ValueError):
    """A pedestrian of a scenario cannot be placed (no data, no free line through its crossing point)."""


@dataclass(frozen=True)
class PedState:
    id: str
    x: float
    y: float
    vx: float
    vy: float
    radius: float


@dataclass(frozen=True)
class ScriptedPedestrian:
    id: str
    x0: float
    y0: float
    heading: float
    speed: float
    t0: float
    t1: float
    radius: float = 0.25
    kind: str = "scripted"
    role: str = "crossing"  # relative to the person's path: crossing, oncoming or along

    def state(self, t: float) -> PedState | None:
        if not self.t0 <= t <= self.t1:
            return None
        vx, vy = self.speed * math.cos(self.heading), self.speed * math.sin(self.heading)
        return PedState(self.id, self.x0 + vx * (t - self.t0), self.y0 + vy * (t - self.t0), vx, vy, self.radius)

    def path(self) -> np.ndarray:
        s0, s1 = self.state(self.t0), self.state(self.t1)
        assert s0 is not None and s1 is not None
        return np.array([[s0.x, s0.y], [s1.x, s1.y]])


@dataclass(frozen=True)
class RecordedPedestrian:
    id: str
    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    radius: float = 0.25
    source: str = ""
    kind: str = "recorded"
    role: str = "crossing"

    def state(self, t: float) -> PedState | None:
        if not self.t[0] <= t <= self.t[-1]:
            return None
        k = min(max(int(np.searchsorted(self.t, t)) - 1, 0), len(self.t) - 2)
        dt = self.t[k + 1] - self.t[k]
        f = (t - self.t[k]) / dt if dt > 0 else 0.0
        vx, vy = (self.x[k + 1] - self.x[k]) / dt, (self.y[k + 1] - self.y[k]) / dt
        return PedState(self.id, float(self.x[k] + f * (self.x[k + 1] - self.x[k])),
                        float(self.y[k] + f * (self.y[k + 1] - self.y[k])), float(vx), float(vy), self.radius)  # fmt: skip

    def path(self) -> np.ndarray:
        return np.column_stack([self.x, self.y])


@dataclass
class Crowd:
    pedestrians: list[Any]

    def states(self, t: float) -> list[PedState]:
        return [s for p in self.pedestrians if (s := p.state(t)) is not None]

    def __len__(self) -> int:
        return len(self.pedestrians)


# ---------------------------------------------------------------------- recorded tracks
def data_root() -> Path:
    from shared.settings import REPO_ROOT

    return REPO_ROOT.parent / "shared" / "data" / "pedestrians"


def read_thor3(path: str | Path) -> list[tuple[int, np.ndarray, np.ndarray, np.ndarray]]:
    """THÖR3 rows ``time_s, person_id, x_m, y_m, …`` → (person id, t, x, y) per person, split at gaps > 1 s."""
    p = Path(path)
    if not p.is_file():
        raise CrowdError(f"{p}: no such file (the THÖR3 tracks are in ../shared/data/pedestrians/thor3)")
    try:
        a = np.loadtxt(p, delimiter=",", usecols=(0, 1, 2, 3), ndmin=2)
    except ValueError as exc:
        raise CrowdError(f"{p}: not THÖR3 rows 'time_s, person_id, x_m, y_m, …' ({exc})") from None
    out = []
    for pid in np.unique(a[:, 1]).astype(int):
        r = a[a[:, 1] == pid]
        r = r[np.argsort(r[:, 0])]
        cuts = np.flatnonzero(np.diff(r[:, 0]) > 1.0) + 1
        for seg in np.split(r, cuts):
            if len(seg) >= 2:
                out.append((int(pid), seg[:, 0].copy(), seg[:, 2].copy(), seg[:, 3].copy()))
    return out


def dataset_tracks(dataset: str) -> list[tuple[int, np.ndarray, np.ndarray, np.ndarray]]:
    """The tracks of ``thor3``, ``eth_ucy/<scene>`` or a file (see module docstring)."""
    if dataset == "thor3":
        return read_thor3(data_root() / "thor3" / "thor3_exp3_run2.csv")
    path = data_root() / "eth_ucy" / (dataset.split("/", 1)[1] + ".txt") if dataset.startswith("eth_ucy/") else Path(dataset)
    if path.suffix == ".csv":
        return read_thor3(path)
    from shared.behaviour.pedestrians import PedestrianDataError, read_tracks

    try:
        return [(tr.pid, tr.t, tr.x, tr.y) for tr in read_tracks(path)]
    except PedestrianDataError as exc:
        raise CrowdError(str(exc)) from None


def walking_tracks(tracks: Sequence[tuple[int, np.ndarray, np.ndarray, np.ndarray]], min_length: float = 6.0,
                   speeds: tuple[float, float] = (0.5, 1.8)) -> list[tuple[int, np.ndarray, np.ndarray, np.ndarray]]:  # fmt: skip
    """The tracks that walk at least ``min_length`` metres at a mean speed within ``speeds``."""
    out = []
    for pid, t, x, y in tracks:
        length = float(np.hypot(np.diff(x), np.diff(y)).sum())
        dur = float(t[-1] - t[0])
        if length >= min_length and dur > 0 and speeds[0] <= length / dur <= speeds[1]:
            out.append((pid, t, x, y))
    return out


# ---------------------------------------------------------------------- placing people
def _free_extent(walls: WallCheck, cx: float, cy: float, heading: float, radius: float,
                 reach: float = 30.0) -> tuple[float, float]:  # fmt: skip
    """How far a body of ``radius`` can walk from (cx, cy) backwards and forwards along ``heading``."""
    d = np.arange(0.0, reach, 0.05)
    out = []
    for sgn in (-1.0, 1.0):
        xs, ys = cx + sgn * d * math.cos(heading), cy + sgn * d * math.sin(heading)
        ok = walls.clearance(xs, ys) >= radius + 0.05
        bad = np.flatnonzero(~ok)
        out.append(float(d[bad[0] - 1]) if len(bad) and bad[0] > 0 else (0.0 if len(bad) else float(d[-1])))
    return out[0], out[1]


def role_of(heading: float, tangent: float) -> str:
    """``crossing`` (45°–135° from the path's direction), ``oncoming`` (more) or ``along`` (less)."""
    d = abs(math.remainder(heading - tangent, 2 * math.pi))
    return "along" if d < math.pi / 4 else "oncoming" if d > 3 * math.pi / 4 else "crossing"


def _crossing(spec: Any, path: Any) -> tuple[float, float, float, float]:
    """The crossing point, the walking direction of a pedestrian spec and the path's direction there."""
    px, py = np.asarray(path.x, float), np.asarray(path.y, float)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(px), np.diff(py)))])
    if spec.at is not None:
        cx, cy = float(spec.at[0]), float(spec.at[1])
        k = int(np.argmin(np.hypot(px - cx, py - cy)))
    else:
        k = int(np.searchsorted(s, min(spec.route_s_m, s[-1])))
        k = min(k, len(px) - 1)
        cx, cy = float(px[k]), float(py[k])
    lo, hi = max(0, k - 3), min(len(px) - 1, k + 3)
    tangent = math.atan2(py[hi] - py[lo], px[hi] - px[lo]) if hi > lo else 0.0
    cx, cy = cx - spec.lateral_m * math.sin(tangent), cy + spec.lateral_m * math.cos(tangent)
    if spec.heading_rad is not None:
        return cx, cy, float(spec.heading_rad), tangent
    return cx, cy, tangent - math.pi / 2 if spec.side == "left" else tangent + math.pi / 2, tangent


def scripted(spec: Any, pid: str, path: Any, walls: WallCheck) -> ScriptedPedestrian:
    cx, cy, h, tangent = _crossing(spec, path)
    if walls.clearance(np.array([cx]), np.array([cy]))[0] < spec.radius_m:
        raise CrowdError(f"pedestrian {pid}: crossing point ({cx:.2f}, {cy:.2f}) is not free for a body of {spec.radius_m} m")
    back, ahead = _free_extent(walls, cx, cy, h, spec.radius_m)
    if spec.length_m is not None:
        back, ahead = min(back, spec.length_m / 2), min(ahead, spec.length_m / 2)
    t0 = spec.t_s - back / spec.speed_mps
    return ScriptedPedestrian(pid, cx - back * math.cos(h), cy - back * math.sin(h), h, spec.speed_mps, t0,
                              spec.t_s + ahead / spec.speed_mps, spec.radius_m, role=role_of(h, tangent))  # fmt: skip


def recorded(spec: Any, pid: str, path: Any, walls: WallCheck, seed: int) -> RecordedPedestrian:
    tracks = dataset_tracks(spec.dataset)
    if spec.track is not None:
        pool = [tr for tr in tracks if tr[0] == spec.track]
        if not pool:
            raise CrowdError(f"pedestrian {pid}: no person {spec.track} in {spec.dataset}")
        _id, t, x, y = max(pool, key=lambda tr: len(tr[1]))
    else:
        pool = walking_tracks(tracks)
        if not pool:
            raise CrowdError(f"pedestrian {pid}: {spec.dataset} has no track walking ≥ 6 m at 0.5–1.8 m/s")
        _id, t, x, y = pool[int(np.random.default_rng(seed).integers(len(pool)))]
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
    m = int(np.searchsorted(s, s[-1] / 2))
    a, b = int(np.searchsorted(s, s[m] - 1.0)), min(len(s) - 1, int(np.searchsorted(s, s[m] + 1.0)))
    own = math.atan2(y[b] - y[a], x[b] - x[a]) if b > a else 0.0
    cx, cy, h, tangent = _crossing(spec, path)
    rot = h - own
    c, sn = math.cos(rot), math.sin(rot)
    dx, dy = x - x[m], y - y[m]
    X, Y = cx + c * dx - sn * dy, cy + sn * dx + c * dy
    T = t - t[m] + spec.t_s
    ok = walls.clearance(X, Y) >= spec.radius_m + 0.05
    if not ok[m]:
        raise CrowdError(f"pedestrian {pid}: crossing point ({cx:.2f}, {cy:.2f}) is not free for a body of {spec.radius_m} m")
    lo, hi = m, m
    while lo > 0 and ok[lo - 1]:
        lo -= 1
    while hi < len(ok) - 1 and ok[hi + 1]:
        hi += 1
    if hi - lo < 2:
        raise CrowdError(f"pedestrian {pid}: the track leaves the free space at once around ({cx:.2f}, {cy:.2f})")
    return RecordedPedestrian(pid, T[lo:hi + 1], X[lo:hi + 1], Y[lo:hi + 1], spec.radius_m, f"{spec.dataset}#{_id}",
                              role=role_of(h, tangent))  # fmt: skip


def build_crowd(specs: Sequence[Any], fmap: Any, path: Any, *, seed: int = 0) -> Crowd:
    """The scenario's pedestrians on ``fmap`` around the person's own ``path`` (a sampled path with x, y)."""
    if not specs:
        return Crowd([])
    walls = WallCheck(fmap)
    peds: list[Any] = []
    for i, spec in enumerate(specs):
        pid = spec.id or f"p{i + 1}"
        peds.append(scripted(spec, pid, path, walls) if spec.kind == "scripted" else recorded(spec, pid, path, walls, seed + i))
    ids = [p.id for p in peds]
    if len(set(ids)) != len(ids):
        raise CrowdError(f"pedestrian ids repeat: {ids}")
    return Crowd(peds)
