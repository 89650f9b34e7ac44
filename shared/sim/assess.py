"""Recorded people against the guidance: open-loop replay of real walks (``humanav assess``).

What is measured is how hard the walker *would* push a person who walked this track: the
walker's pose follows the track exactly and the person is not moved by the torque.

Per track and goal (its own last point, or a destination given for all):

1. **Mission** — the same route planning as ``POST /robots/{id}/destination``
   (:func:`shared.bmap.route_reference.route_reference` → Mission), from the track's first point.
2. **Walker motion** — a smoothing spline of x(t), y(t) sampled at ``rate_hz`` (50 Hz, the
   controller's rate): heading from the path's tangent (held while the person stands), speed, curvature,
   and the front-wheel angles that realise that curvature (Ackermann,
   :func:`shared.guidance.kinematics.ackermann_angles`).
3. **Classification** — the track's own samples at their own timestamps go through the live
   reconstruction (:class:`shared.behaviour.reconstruction.PathReconstructor`) and the classifier
   (:func:`shared.guidance.confidence.window_confidence`): exactly what the reconstructor and
   classifier services do with a pose stream.
4. **Guidance** — one :class:`shared.guidance.guidance.Guidance` per law, stepped at every motion
   sample with the latest pose, wheel state and confidence (with their times): the controller's code.

Scoring, the same for every law (so rivals are compared over the same interval, same inputs):
the **assessed interval** starts at the first classified window (before it the behavioural law has
nothing to go on and outputs zero, the baselines push: that time is not scored for anyone and is
reported as ``pre_window_s``) and ends at the track's end. Per law:

- ``intervention`` — share of the assessed time with max(|τ_l|, |τ_r|) > ``sim.perception_threshold_nm``;
  ``intervention_at`` the same at 0.25 / 0.5 / 1.0 N·m;
- ``mean_abs_torque_nm`` — time-mean of max(|τ_l|, |τ_r|);
- ``lambda_mean``, ``graded_fraction`` — mean λ and share of guiding time with 0.1 < λ < 0.9;
- ``max_torque_step_nm`` — the largest change of a wheel's torque between two commands;
- ``degraded_s`` — time in mode ``degraded`` in the assessed interval plus the unscored pre-window time.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from shared.bus.messages import Pose, WheelState
from shared.guidance.confidence import window_confidence
from shared.guidance.guidance import LAWS, Guidance, GuidanceInputs
from shared.guidance.kinematics import ackermann_angles

ROBOT = "walker1"
THRESHOLDS_NM = (0.25, 0.5, 1.0)
DEFAULT_LAWS = ("behavioural", "baseline", "fixed-lambda")


class AssessError(ValueError):
    """A track or goal that cannot be assessed; the message names the file (and line) and what is wrong."""


class AssessSkip(AssessError):
    """A good track with nothing to assess (e.g. its goal is where it starts): reported as skipped."""


@dataclass(frozen=True)
class RecordedTrack:
    """One person's recorded walk: times (s, strictly increasing) and positions (m) in the map's frame."""

    name: str
    t: np.ndarray
    x: np.ndarray
    y: np.ndarray

    def __post_init__(self) -> None:
        if len(self.t) < 2:
            raise AssessError(f"{self.name}: fewer than 2 points")
        if not (np.all(np.isfinite(self.t)) and np.all(np.isfinite(self.x)) and np.all(np.isfinite(self.y))):
            raise AssessError(f"{self.name}: non-finite values")
        bad = np.nonzero(np.diff(self.t) <= 0)[0]
        if len(bad):
            raise AssessError(f"{self.name}: time does not increase at point {int(bad[0]) + 2}")

    @property
    def length_m(self) -> float:
        return float(np.hypot(np.diff(self.x), np.diff(self.y)).sum())

    @property
    def end(self) -> tuple[float, float]:
        return float(self.x[-1]), float(self.y[-1])

    @property
    def start(self) -> tuple[float, float]:
        return float(self.x[0]), float(self.y[0])


@dataclass(frozen=True)
class WalkerMotion:
    """The walker's pose along a track at a fixed rate (see module docstring, step 2)."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    v: np.ndarray
    kappa: np.ndarray
    alpha_left: np.ndarray
    alpha_right: np.ndarray


def walker_motion(track: RecordedTrack, *, rate_hz: float = 50.0, wheelbase: float = 0.6, track_m: float = 0.5,
                  alpha_limit: float = 1.2, standing_mps: float = 0.05, kappa_span_m: float = 0.25) -> WalkerMotion:  # fmt: skip
    """Smoothing spline of the track (GCV-chosen smoothing per axis) sampled at ``rate_hz``: position and heading
    from the spline, curvature from the heading over ± ``kappa_span_m`` of arc."""
    from scipy.interpolate import make_smoothing_spline

    t0, t1 = float(track.t[0]), float(track.t[-1])
    ts = np.arange(t0, t1 + 1e-9, 1.0 / rate_hz)
    if len(track.t) >= 5:
        sx, sy = make_smoothing_spline(track.t, track.x), make_smoothing_spline(track.t, track.y)
        x, y = sx(ts), sy(ts)
        dx, dy = sx.derivative(1)(ts), sy.derivative(1)(ts)
    else:  # too few points for a smoothing spline: piecewise linear
        x, y = np.interp(ts, track.t, track.x), np.interp(ts, track.t, track.y)
        dx, dy = np.gradient(x, ts) if len(ts) > 1 else np.zeros(1), np.gradient(y, ts) if len(ts) > 1 else np.zeros(1)
    v = np.hypot(dx, dy)
    moving = v > standing_mps
    raw = np.arctan2(dy, dx)
    theta = np.empty_like(raw)
    first = int(np.argmax(moving)) if moving.any() else 0
    last = raw[first]
    for i in range(len(raw)):  # hold the heading while the person stands
        if moving[i]:
            last = raw[i]
        theta[i] = last
    # curvature as the heading's rate over ± kappa_span_m of arc: a cubic spline's own second derivative wiggles at
    # the recording's sample rate (2.5 Hz), which the law's damping would feel as steering the person never did
    s_arc = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
    th_u = np.unwrap(theta)
    lo = np.interp(s_arc - kappa_span_m, s_arc, th_u)
    hi = np.interp(s_arc + kappa_span_m, s_arc, th_u)
    span = np.interp(s_arc + kappa_span_m, s_arc, s_arc) - np.interp(s_arc - kappa_span_m, s_arc, s_arc)
    kappa = np.where(moving & (span > 1e-6), (hi - lo) / np.maximum(span, 1e-6), 0.0)
    kappa = np.clip(kappa, -1.0 / wheelbase, 1.0 / wheelbase)
    al, ar = np.zeros_like(kappa), np.zeros_like(kappa)
    for i, (k, vi) in enumerate(zip(kappa, v, strict=True)):
        a, b = ackermann_angles(max(vi, standing_mps) * k, max(vi, standing_mps), wheelbase, track_m)
        al[i], ar[i] = max(-alpha_limit, min(alpha_limit, a)), max(-alpha_limit, min(alpha_limit, b))
    return WalkerMotion(ts, x, y, theta, np.where(moving, v, 0.0), kappa, al, ar)


@dataclass
class _LawTrace:
    torque: list[tuple[float, float]] = field(default_factory=list)
    lam: list[float] = field(default_factory=list)
    mode: list[str] = field(default_factory=list)


def _weights(t: np.ndarray) -> np.ndarray:
    if len(t) < 2:
        return np.ones(len(t))
    dt = np.diff(t, append=t[-1])
    dt[-1] = dt[-2]
    return dt


def score(t: np.ndarray, torque: np.ndarray, lam: np.ndarray, mode: Sequence[str], scored: np.ndarray, *,
          threshold: float, pre_window_s: float) -> dict[str, Any]:  # fmt: skip
    """The per-law numbers of one track over the samples where ``scored`` is true (module docstring)."""
    w = _weights(t) * scored
    total = float(w.sum())
    mag = np.maximum(np.abs(torque[:, 0]), np.abs(torque[:, 1])) if len(torque) else np.zeros(0)
    guiding = np.array([m == "guiding" for m in mode], bool)
    degraded = np.array([m == "degraded" for m in mode], bool)
    gw = float((w * guiding).sum())

    def frac(mask: np.ndarray) -> float | None:
        return None if total <= 0 else round(float((w * mask).sum() / total), 4)

    steps = np.abs(np.diff(torque, axis=0)).max() if len(torque) > 1 else 0.0
    return {
        "intervention": frac(mag > threshold),
        "intervention_at": {f"{thr:g}": frac(mag > thr) for thr in THRESHOLDS_NM},
        "mean_abs_torque_nm": None if total <= 0 else round(float((w * mag).sum() / total), 4),
        "lambda_mean": None if gw <= 0 else round(float((w * guiding * lam).sum() / gw), 4),
        "graded_fraction": None if gw <= 0 else round(float((w * guiding * ((lam > 0.1) & (lam < 0.9))).sum() / gw), 4),
        "max_torque_step_nm": round(float(steps), 4),
        "degraded_s": round(float((w * degraded).sum()) + pre_window_s, 3),
    }


def assess_track(track: RecordedTrack, *, fmap: Any, bmap: Any, model: Any, settings: Any,
                 goal: tuple[float, float] | None = None, laws: Iterable[str] = DEFAULT_LAWS,
                 keep_traces: bool = False) -> dict[str, Any]:  # fmt: skip
    """Replay one track through the guidance (every law in ``laws``); see the module docstring."""
    from shared.behaviour.reconstruction import PathReconstructor
    from shared.bmap.route_reference import RouteError, route_reference

    laws = tuple(laws)
    for law in laws:
        if law not in LAWS:
            raise AssessError(f"unknown controller {law!r}; known: {', '.join(LAWS)}")
    goal = goal if goal is not None else track.end
    if not fmap.contains(*track.start):
        raise AssessError(f"{track.name}: the track starts at ({track.start[0]:g}, {track.start[1]:g}), outside the "
                          f"free space of map {fmap.name!r}")  # fmt: skip
    try:
        rr = route_reference(bmap, fmap, track.start, goal, model=model)
    except RouteError as exc:
        raise AssessError(f"{track.name}: {exc}") from exc
    mission = rr.to_mission("assess", ROBOT)
    if len(mission.route_x_m) < 2 or math.hypot(goal[0] - track.start[0], goal[1] - track.start[1]) < mission.goal_tolerance_m:
        raise AssessSkip(f"{track.name}: the goal ({goal[0]:g}, {goal[1]:g}) is within {mission.goal_tolerance_m:g} m of the "
                         "start: nothing to guide")  # fmt: skip
    w = settings.walker
    motion = walker_motion(track, rate_hz=settings.controller.rate_hz, wheelbase=w.wheelbase_m, track_m=w.track_m,
                           alpha_limit=w.alpha_limit_rad)  # fmt: skip
    # classification at the track's own timestamps (the reconstructor and classifier services' code)
    rec = PathReconstructor(n=settings.windows.n, ds=settings.windows.ds_m)
    confs: list[tuple[float, Any]] = []
    for i, (ti, xi, yi) in enumerate(zip(track.t, track.x, track.y, strict=True)):
        win = rec.push(float(ti), float(xi), float(yi))
        if win is not None:
            confs.append((float(ti), window_confidence(model, win.features, robot_id=ROBOT, seq=i, x_m=float(win.x),
                                                       y_m=float(win.y), s_m=float(win.s))))  # fmt: skip
    guides = {law: Guidance(settings, law=law) for law in laws}
    for g in guides.values():
        g.set_mission(mission, float(motion.t[0]))
    traces = {law: _LawTrace() for law in laws}
    ci = -1
    for k, t in enumerate(motion.t):
        while ci + 1 < len(confs) and confs[ci + 1][0] <= t + 1e-9:
            ci += 1
        pose = Pose(robot_id=ROBOT, seq=k, x_m=float(motion.x[k]), y_m=float(motion.y[k]), theta_rad=float(motion.theta[k]),
                    v_mps=float(min(motion.v[k], 19.0)), odom_seq=k)  # fmt: skip
        wheels = WheelState(robot_id=ROBOT, seq=k, alpha_left_rad=float(motion.alpha_left[k]),
                            alpha_right_rad=float(motion.alpha_right[k]))  # fmt: skip
        inp = GuidanceInputs(pose=pose, pose_t=float(t), wheels=wheels, wheels_t=float(t),
                             confidence=confs[ci][1] if ci >= 0 else None,
                             confidence_t=confs[ci][0] if ci >= 0 else -math.inf)  # fmt: skip
        for law, g in guides.items():
            out = g.step(inp, float(t))
            tr = traces[law]
            tr.torque.append((out.torque_left, out.torque_right))
            tr.lam.append(out.lam)
            tr.mode.append(out.mode)
    t_first = confs[0][0] if confs else math.inf
    scored = motion.t >= t_first - 1e-9
    pre = float(min(t_first, motion.t[-1]) - motion.t[0])
    thr = settings.sim.perception_threshold_nm
    res: dict[str, Any] = {
        "file": track.name, "goal": [round(float(goal[0]), 3), round(float(goal[1]), 3)],
        "length_m": round(track.length_m, 3), "duration_s": round(float(motion.t[-1] - motion.t[0]), 3),
        "assessed_s": round(float(_weights(motion.t)[scored].sum()), 3), "pre_window_s": round(pre, 3),
        "windows": len(confs), "route_m": round(float(rr.path.s[-1]), 3) if len(rr.path.s) else 0.0,
        "controllers": {},
    }  # fmt: skip
    for law, tr in traces.items():
        res["controllers"][law] = score(motion.t, np.asarray(tr.torque, float).reshape(-1, 2), np.asarray(tr.lam, float),
                                        tr.mode, scored, threshold=thr, pre_window_s=pre)  # fmt: skip
    if keep_traces:
        res["_traces"] = {"motion": motion, "laws": traces, "confidences": confs, "mission": mission}
    return res


def summarise(results: Sequence[dict[str, Any]], laws: Sequence[str]) -> dict[str, Any]:
    """Means over tracks (each track weighted equally) and pooled over assessed time, per law; ratios of the
    means with their raw numerator and denominator (no floors)."""
    ok = [r for r in results if "controllers" in r]
    out: dict[str, Any] = {"tracks": len(results), "assessed": len(ok), "errors": sum("error" in r for r in results),
                           "skipped": sum("skipped" in r for r in results), "controllers": {}}
    for law in laws:
        rows = [r["controllers"][law] for r in ok
                if law in r["controllers"] and r["controllers"][law]["intervention"] is not None]
        secs = [r["assessed_s"] for r in ok if law in r["controllers"] and r["controllers"][law]["intervention"] is not None]

        def mean(key: str, rows: list[dict[str, Any]] = rows) -> float | None:
            v = [x[key] for x in rows if x.get(key) is not None]
            return round(float(np.mean(v)), 4) if v else None

        pooled = (round(float(sum(r["intervention"] * s for r, s in zip(rows, secs, strict=True)) / sum(secs)), 4)
                  if secs and sum(secs) > 0 else None)  # fmt: skip
        out["controllers"][law] = {
            "tracks": len(rows), "intervention_mean": mean("intervention"), "intervention_pooled": pooled,
            "intervention_at_mean": {f"{thr:g}": round(float(np.mean([x["intervention_at"][f"{thr:g}"] for x in rows])), 4)
                                     if rows else None for thr in THRESHOLDS_NM},
            "mean_abs_torque_nm": mean("mean_abs_torque_nm"), "lambda_mean": mean("lambda_mean"),
            "graded_fraction": mean("graded_fraction"),
            "max_torque_step_nm": max((x["max_torque_step_nm"] for x in rows), default=None),
            "degraded_s_total": round(float(sum(x["degraded_s"] for x in rows)), 2),
        }  # fmt: skip
    c = out["controllers"]
    if "behavioural" in c:
        for rival in ("baseline", "fixed-lambda"):
            if rival in c:
                num, den = c["behavioural"]["intervention_mean"], c[rival]["intervention_mean"]
                out[f"ratio_behavioural_vs_{rival}"] = ratio(num, den)
    return out


def ratio(num: float | None, den: float | None) -> dict[str, Any]:
    """``{"value", "numerator", "denominator"}``; value None where the denominator is 0 or missing (no floor)."""
    return {"value": None if num is None or not den else round(num / den, 4), "numerator": num, "denominator": den}


# ---------------------------------------------------------------------- many track files
def load_track(path: str, fmap: Any) -> RecordedTrack:
    """A ``t,x,y`` file as a :class:`RecordedTrack`, refused (AssessError naming file and line) when it is not a
    track (see :func:`shared.behaviour.tracks.read_track_lines`), leaves the map, or starts in a wall."""
    import shapely
    from shapely.geometry import Polygon

    from shared.behaviour.tracks import TrackError, read_track_lines

    try:
        t, x, y, lines = read_track_lines(path, min_points=2)
    except TrackError as exc:
        raise AssessError(str(exc)) from exc
    out = ~shapely.contains_xy(Polygon(fmap.boundary), x, y)
    if out.any():
        i = int(np.argmax(out))
        raise AssessError(f"{path}:{int(lines[i])}: ({x[i]:g}, {y[i]:g}) is outside map {fmap.name!r} "
                          f"(bounds {tuple(round(v, 2) for v in fmap.bounds)}): is it the map these tracks were recorded in?")
    if not bool(fmap.contains(float(x[0]), float(y[0]))):
        raise AssessError(f"{path}:{int(lines[0])}: the track starts at ({x[0]:g}, {y[0]:g}), inside a wall or obstacle of "
                          f"map {fmap.name!r}")  # fmt: skip
    return RecordedTrack(str(path), t, x, y)


def assess_files(paths: Sequence[str], *, fmap: Any, bmap: Any, model: Any, settings: Any,
                 goal: tuple[float, float] | None = None, wrong_goals: bool = False, seed: int = 0,
                 laws: Iterable[str] = DEFAULT_LAWS) -> dict[str, Any]:  # fmt: skip
    """:func:`assess_track` on every file (its own goal, ``goal`` for all, or with ``wrong_goals`` the end of another
    track ≥ 4 m from its own end and ≥ 60° off its direction, seeded); a file that cannot be assessed gets
    ``{"file", "error"}`` and the others are still assessed. Returns ``{"tracks": [...], "summary": {...}}``."""
    from shared.sim.recorded import wrong_goals as pick_wrong

    laws = tuple(laws)
    for law in laws:
        if law not in LAWS:
            raise AssessError(f"unknown controller {law!r}; known: {', '.join(LAWS)}")
    if goal is not None and not bool(fmap.contains(float(goal[0]), float(goal[1]))):
        raise AssessError(f"goal ({goal[0]:g}, {goal[1]:g}) is inside a wall or outside the free space of map {fmap.name!r}")
    loaded: list[RecordedTrack | dict[str, Any]] = []
    for p in paths:
        try:
            loaded.append(load_track(p, fmap))
        except AssessError as exc:
            loaded.append({"file": str(p), "error": str(exc)})
    good = [t for t in loaded if isinstance(t, RecordedTrack)]
    goals: dict[int, tuple[float, float] | None] = {}
    if wrong_goals:
        goals = {id(t): g for t, g in zip(good, pick_wrong(good, seed=seed), strict=True)}
    results: list[dict[str, Any]] = []
    for t in loaded:
        if not isinstance(t, RecordedTrack):
            results.append(t)
            continue
        g = goals.get(id(t)) if wrong_goals else goal
        if wrong_goals and g is None:
            results.append({"file": t.name, "skipped": "no other track ends ≥ 4 m from its end and ≥ 60° off its direction"})
            continue
        try:
            results.append(assess_track(t, fmap=fmap, bmap=bmap, model=model, settings=settings, goal=g, laws=laws))
        except AssessSkip as exc:
            results.append({"file": t.name, "skipped": str(exc)})
        except AssessError as exc:
            results.append({"file": t.name, "error": str(exc)})
    return {"tracks": results, "summary": summarise(results, laws)}


def paired_ratio(own: Sequence[dict[str, Any]], other: Sequence[dict[str, Any]], laws: Sequence[str]) -> dict[str, Any]:
    """Per law, mean intervention over the tracks assessed in both runs (same files), and other ÷ own with its raw
    numerator and denominator."""
    a = {r["file"]: r for r in own if "controllers" in r}
    b = {r["file"]: r for r in other if "controllers" in r}
    both = sorted(set(a) & set(b))
    out: dict[str, Any] = {"tracks": len(both)}
    for law in laws:
        xs = [a[f]["controllers"][law]["intervention"] for f in both if a[f]["controllers"][law]["intervention"] is not None
              and b[f]["controllers"][law]["intervention"] is not None]  # fmt: skip
        ys = [b[f]["controllers"][law]["intervention"] for f in both if a[f]["controllers"][law]["intervention"] is not None
              and b[f]["controllers"][law]["intervention"] is not None]  # fmt: skip
        num = round(float(np.mean(ys)), 4) if ys else None
        den = round(float(np.mean(xs)), 4) if xs else None
        out[law] = ratio(num, den)
    return out
