"""Evaluation metrics of one simulated run, and the summary over runs (the paper's study as numbers).

A run is recorded as time series (:class:`RunRecord`, times in seconds from the person's
start): the torque applied to each front wheel (motor bridge), the ground truth (sim), the
localiser's pose matched to the ground truth sample it was computed from, the controller's
mode / λ / confidence, the route of the mission and the simulator's events.

Per-run metrics (:func:`run_metrics`):

- ``goal_reached`` / ``goal_time_s`` — the walker came within the goal tolerance
  (``controller.goal_tolerance_m``, 0.5 m) of the mission goal, and when (s after the person started).
- **scored interval** — from the first classified window of the run (``first_window_s``: before it
  the behavioural law has nothing to go on and outputs zero while the baselines push) to the run's
  end, for *every* controller, so rivals are compared over the same time; ``pre_window_s`` is the
  unscored start, ``degraded_s`` that plus the time in mode ``degraded`` within the scored interval.
- ``intervention_fraction`` — share of the scored time with max(|τ_l|, |τ_r|) above the
  perception threshold ``sim.perception_threshold_nm`` (default 0.5 N·m): the time the
  person feels the walker steer; ``intervention_at`` the same at 0.25 / 0.5 / 1.0 N·m.
- ``mean_abs_torque_nm`` — time-mean of max(|τ_l|, |τ_r|) over the scored time; ``rms_torque_nm``
  — √mean((τ_l² + τ_r²)/2); ``max_torque_step_nm`` — largest change of a wheel's torque between
  two consecutive samples.
- ``graded_fraction`` — share of the guiding time with 0.1 < λ < 0.9: how graded the confidence is.
- ``max_route_distance_m`` — largest distance of the walker (ground truth) from the
  mission's route.
- ``disengagements`` — entries of the controller into mode ``disengaged``;
  ``disengaged_in_danger_s`` — time disengaged while inside a danger zone (must be 0).
- ``collisions`` — wall contacts reported by the simulator (``collision`` events).
- ``localisation_rms_m`` / ``localisation_max_m`` — position error of the localiser's pose
  against the ground truth sample of the same odometry sequence number.

With other people in the world (:func:`pedestrian_metrics`, runs of ``humanav demo --scenario``):

- ``pedestrians`` — per person: ``min_gap_m``, the smallest gap between the walker's footprint (the
  circle of ``walker.body_radius_m`` centred ``walker.body_offset_m`` ahead of the rear axle, from the
  ground truth) and the person's disc, and when (``t_min_s``); ``contacts`` (the simulator's
  ``pedestrian`` events: gap ≤ 0); ``rejoin_m`` / ``rejoin_s`` — after the closest approach (for a person
  who came within 1.5 m), the distance the walker travelled (and the time) until it was back within
  ``rejoin_tolerance_m`` (0.3 m) of the route and stayed there for 1 s (or to the run's end); 0 if it never
  left; None if it never came back.
- ``min_pedestrian_gap_m`` (``min_crossing_gap_m``: of the people whose walk crosses the route, 45°–135° to it;
  :func:`shared.sim.crowd.role_of`), ``pedestrian_collisions`` (``pedestrian_collisions_standing``: of them, those
  with the walker standing still — walked into), ``max_rejoin_m`` (None when some person's is None),
  ``detour_s`` (time a detour was the reference), ``blocked_s`` (time in mode ``blocked``: an obstacle in
  the way, no safe detour), ``obstacles_max`` (obstacles the controller kept at once).

The run ends at the goal (plus a short settle), when the person stops at their own goal,
or at ``sim.mission_timeout_s``; only samples up to that end are counted.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from shared.bus.messages import DEFAULT_GOAL_TOLERANCE_M

COMPLIANT = ("diligent", "alternative")


@dataclass
class RunRecord:
    map: str
    profile: str
    controller: str
    person: int = 0  # which person of the profile (the scenario seed offset of ``humanav demo --people``)
    # motor bridge applied torque: (t, τ_l, τ_r)
    torque: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    # ground truth (t, x, y, θ)
    truth: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    # localiser error samples (t, |e_xy|)
    loc_err: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    # controller diagnostics (t, mode code, λ, ε, in_danger)
    diag: np.ndarray = field(default_factory=lambda: np.zeros((0, 5)))
    route: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    goal: tuple[float, float] | None = None
    events: list[tuple[float, str, str]] = field(default_factory=list)
    duration_s: float = 0.0
    notes: list[str] = field(default_factory=list)
    first_window_s: float | None = None  # the first classified window (s after the start); None = none in the run
    # the world's other people: (t, index into ped_ids, x, y, radius)
    peds: np.ndarray = field(default_factory=lambda: np.zeros((0, 5)))
    ped_ids: list[str] = field(default_factory=list)
    ped_roles: list[str] = field(default_factory=list)  # per ped_ids: crossing, oncoming or along the route
    # the controller's obstacle diagnostics: (t, obstacles kept, detour in force 0/1)
    obstacles: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))


MODES = ("idle", "guiding", "disengaged", "degraded", "blocked")
THRESHOLDS_NM = (0.25, 0.5, 1.0)


def mode_code(mode: str) -> int:
    return MODES.index(mode) if mode in MODES else -1


def _route_distance(route: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Distance of each point to the route polyline."""
    if len(route) < 2 or len(pts) == 0:
        return np.zeros(len(pts))
    a = route[:-1][None, :, :]
    b = route[1:][None, :, :]
    p = pts[:, None, :]
    ab = b - a
    denom = np.maximum((ab**2).sum(-1), 1e-12)
    t = np.clip(((p - a) * ab).sum(-1) / denom, 0.0, 1.0)
    proj = a + t[..., None] * ab
    return np.sqrt(((p - proj) ** 2).sum(-1)).min(axis=1)


def _time_weights(t: np.ndarray) -> np.ndarray:
    if len(t) < 2:
        return np.ones(len(t))
    dt = np.diff(t, append=t[-1])
    dt[-1] = np.median(dt[:-1]) if len(dt) > 1 else 0.0
    return np.clip(dt, 0.0, 0.2)


def run_metrics(rec: RunRecord, perception_threshold_nm: float = 0.5,
                goal_tolerance_m: float = DEFAULT_GOAL_TOLERANCE_M, *,
                pedestrian_kw: dict[str, float] | None = None) -> dict[str, Any]:  # fmt: skip
    """The metrics of one run (see module docstring)."""
    out: dict[str, Any] = {"map": rec.map, "profile": rec.profile, "controller": rec.controller, "person": rec.person}
    end = rec.duration_s
    goal_t = next((t for t, k, _ in rec.events if k == "goal"), None)
    if goal_t is None and rec.goal is not None and len(rec.truth):
        d = np.hypot(rec.truth[:, 1] - rec.goal[0], rec.truth[:, 2] - rec.goal[1])
        hit = np.nonzero(d < goal_tolerance_m)[0]
        goal_t = float(rec.truth[hit[0], 0]) if len(hit) else None
    out["goal_reached"] = goal_t is not None
    out["goal_time_s"] = None if goal_t is None else round(float(goal_t), 2)
    t_first = rec.first_window_s
    out["first_window_s"] = None if t_first is None else round(float(t_first), 2)
    out["pre_window_s"] = round(float(min(t_first, end) if t_first is not None else end), 2)
    tq = rec.torque[rec.torque[:, 0] <= end] if len(rec.torque) else rec.torque
    if len(tq) and t_first is not None and np.any(tq[:, 0] >= t_first):
        w = _time_weights(tq[:, 0]) * (tq[:, 0] >= t_first)
        mag = np.maximum(np.abs(tq[:, 1]), np.abs(tq[:, 2]))
        tot = max(float(w.sum()), 1e-9)
        out["intervention_fraction"] = round(float((w * (mag > perception_threshold_nm)).sum() / tot), 4)
        out["intervention_at"] = {f"{thr:g}": round(float((w * (mag > thr)).sum() / tot), 4) for thr in THRESHOLDS_NM}
        out["mean_abs_torque_nm"] = round(float((w * mag).sum() / tot), 4)
        out["rms_torque_nm"] = round(float(np.sqrt((w * (tq[:, 1] ** 2 + tq[:, 2] ** 2) / 2).sum() / tot)), 4)
        out["max_torque_nm"] = round(float(mag[tq[:, 0] >= t_first].max()), 3)
        out["max_torque_step_nm"] = round(float(np.abs(np.diff(tq[:, 1:], axis=0)).max()), 3) if len(tq) > 1 else 0.0
    else:  # no classified window in the run: nothing scored (say so; never 0)
        out.update(intervention_fraction=None, intervention_at=None, mean_abs_torque_nm=None, rms_torque_nm=None,
                   max_torque_nm=None, max_torque_step_nm=None)
    tr = rec.truth[rec.truth[:, 0] <= end] if len(rec.truth) else rec.truth
    out["max_route_distance_m"] = (round(float(_route_distance(rec.route, tr[:, 1:3]).max()), 3)
                                   if len(tr) and len(rec.route) >= 2 else None)
    dg = rec.diag[rec.diag[:, 0] <= end] if len(rec.diag) else rec.diag
    dis = mode_code("disengaged")
    if len(dg):
        is_dis = dg[:, 1] == dis
        out["disengagements"] = int(np.sum(is_dis[1:] & ~is_dis[:-1]) + (1 if is_dis[0] else 0))
        w = _time_weights(dg[:, 0])
        out["disengaged_s"] = round(float((w * is_dis).sum()), 2)
        out["disengaged_in_danger_s"] = round(float((w * (is_dis & (dg[:, 4] > 0.5))).sum()), 2)
        out["danger_zone_s"] = round(float((w * (dg[:, 4] > 0.5)).sum()), 2)
        guiding = dg[:, 1] == mode_code("guiding")
        out["guiding_fraction"] = round(float((w * guiding).sum() / max(w.sum(), 1e-9)), 3)
        gw = float((w * guiding).sum())
        out["mean_lambda"] = round(float((w * guiding * dg[:, 2]).sum() / gw), 3) if gw > 0 else None
        graded = (dg[:, 2] > 0.1) & (dg[:, 2] < 0.9)
        out["graded_fraction"] = round(float((w * guiding * graded).sum() / gw), 4) if gw > 0 else None
        scored = dg[:, 0] >= (t_first if t_first is not None else np.inf)
        out["degraded_s"] = round(out["pre_window_s"] + float((w * scored * (dg[:, 1] == mode_code("degraded"))).sum()), 2)
    else:
        out.update(disengagements=0, disengaged_s=0.0, disengaged_in_danger_s=0.0, danger_zone_s=0.0,
                   guiding_fraction=0.0, mean_lambda=None, graded_fraction=None, degraded_s=out["pre_window_s"])  # fmt: skip
    out["collisions"] = sum(1 for t, k, _ in rec.events if k == "collision" and t <= end)
    le = rec.loc_err[rec.loc_err[:, 0] <= end] if len(rec.loc_err) else rec.loc_err
    if len(le):
        out["localisation_rms_m"] = round(float(np.sqrt(np.mean(le[:, 1] ** 2))), 4)
        out["localisation_max_m"] = round(float(le[:, 1].max()), 4)
    else:
        out["localisation_rms_m"] = out["localisation_max_m"] = None
    out["duration_s"] = round(float(end), 2)
    if len(rec.peds) or rec.ped_ids:
        out.update(pedestrian_metrics(rec, **(pedestrian_kw or {})))
    if rec.notes:
        out["notes"] = list(rec.notes)
    return out


def _contact_speed(detail: str) -> float | None:
    """The walker's speed in a ``pedestrian`` contact event's detail (``… v=0.42``), None when absent."""
    _, sep, rest = detail.rpartition(" v=")
    try:
        return float(rest) if sep else None
    except ValueError:
        return None


def _body(truth: np.ndarray, offset: float) -> np.ndarray:
    return np.column_stack([truth[:, 1] + offset * np.cos(truth[:, 3]), truth[:, 2] + offset * np.sin(truth[:, 3])])


def pedestrian_metrics(rec: RunRecord, *, body_radius_m: float = 0.33, body_offset_m: float = 0.3,
                       rejoin_tolerance_m: float = 0.3, interaction_m: float = 1.5,
                       settle_s: float = 1.0) -> dict[str, Any]:  # fmt: skip
    """The walker among other people (see module docstring), up to the run's end."""
    end = rec.duration_s
    tr = rec.truth[rec.truth[:, 0] <= end] if len(rec.truth) else rec.truth
    peds = rec.peds[rec.peds[:, 0] <= end] if len(rec.peds) else rec.peds
    out: dict[str, Any] = {}
    per: list[dict[str, Any]] = []
    dev = _route_distance(rec.route, tr[:, 1:3]) if len(tr) and len(rec.route) >= 2 else np.zeros(len(tr))
    step = np.concatenate([[0.0], np.hypot(np.diff(tr[:, 1]), np.diff(tr[:, 2]))]) if len(tr) else np.zeros(0)
    travelled = np.cumsum(step)
    for k, pid in enumerate(rec.ped_ids):
        rows = peds[peds[:, 1] == k]
        role = rec.ped_roles[k] if k < len(rec.ped_roles) else ""
        item: dict[str, Any] = {"id": pid, "role": role, "min_gap_m": None, "t_min_s": None, "rejoin_m": None, "rejoin_s": None,
                                "contacts": sum(1 for t, kind, d in rec.events if kind == "pedestrian" and t <= end
                                                and f"pedestrian {pid} " in d)}  # fmt: skip
        if len(rows) and len(tr) >= 2:
            bx = np.interp(rows[:, 0], tr[:, 0], _body(tr, body_offset_m)[:, 0])
            by = np.interp(rows[:, 0], tr[:, 0], _body(tr, body_offset_m)[:, 1])
            gap = np.hypot(rows[:, 2] - bx, rows[:, 3] - by) - rows[:, 4] - body_radius_m
            j = int(np.argmin(gap))
            item["min_gap_m"], item["t_min_s"] = round(float(gap[j]), 3), round(float(rows[j, 0]), 2)
            if gap[j] < interaction_m:
                i0 = int(np.searchsorted(tr[:, 0], rows[j, 0]))
                i0 = min(i0, len(tr) - 1)
                ok = dev[i0:] <= rejoin_tolerance_m
                rej = None
                for i in np.flatnonzero(ok):
                    t_i = tr[i0 + i, 0]
                    win = (tr[i0:, 0] >= t_i) & (tr[i0:, 0] <= t_i + settle_s)
                    if ok[win].all():
                        rej = i0 + int(i)
                        break
                if rej is not None:
                    item["rejoin_m"] = round(float(travelled[rej] - travelled[i0]), 2)
                    item["rejoin_s"] = round(float(tr[rej, 0] - tr[i0, 0]), 2)
            else:
                item["rejoin_m"], item["rejoin_s"] = 0.0, 0.0  # never near: nothing to rejoin after
        per.append(item)
    gaps = [p["min_gap_m"] for p in per if p["min_gap_m"] is not None]
    out["pedestrians"] = per
    out["min_pedestrian_gap_m"] = round(min(gaps), 3) if gaps else None
    cg = [p["min_gap_m"] for p in per if p["min_gap_m"] is not None and p["role"] == "crossing"]
    out["min_crossing_gap_m"] = round(min(cg), 3) if cg else None
    out["pedestrian_collisions"] = int(sum(p["contacts"] for p in per))
    # contacts while the walker stood still (the other walked into it: replayed and scripted people do not see it)
    out["pedestrian_collisions_standing"] = sum(1 for t, kind, d in rec.events if kind == "pedestrian" and t <= end
                                                and _contact_speed(d) is not None and _contact_speed(d) < 0.05)  # type: ignore[operator]
    rj = [p["rejoin_m"] for p in per]
    out["max_rejoin_m"] = None if any(r is None for r in rj) or not rj else round(max(rj), 2)
    dg = rec.diag[rec.diag[:, 0] <= end] if len(rec.diag) else rec.diag
    out["blocked_s"] = round(float((_time_weights(dg[:, 0]) * (dg[:, 1] == mode_code("blocked"))).sum()), 2) if len(dg) else 0.0
    ob = rec.obstacles[rec.obstacles[:, 0] <= end] if len(rec.obstacles) else rec.obstacles
    out["detour_s"] = round(float((_time_weights(ob[:, 0]) * (ob[:, 2] > 0.5)).sum()), 2) if len(ob) else 0.0
    out["obstacles_max"] = int(ob[:, 1].max()) if len(ob) else 0
    return out


def _mean(vals: Iterable[float | None]) -> float | None:
    v = [x for x in vals if x is not None]
    return float(np.mean(v)) if v else None


def _interventions(runs: Sequence[dict[str, Any]], controller: str, profiles: Iterable[str]) -> float | None:
    """Mean intervention fraction of ``controller``'s runs with these profiles (None = no run)."""
    ps = set(profiles)
    return _mean(r["intervention_fraction"] for r in runs if r["controller"] == controller and r["profile"] in ps)


def _compliant(runs: Sequence[dict[str, Any]]) -> tuple[float | None, float | None, float | None]:
    """(ours, baseline, ours ÷ baseline) mean intervention over the compliant profiles."""
    ours, base = _interventions(runs, "behavioural", COMPLIANT), _interventions(runs, "baseline", COMPLIANT)
    return ours, base, None if ours is None or not base else round(ours / base, 4)


def ratio(num: float | None, den: float | None, nd: int = 4) -> dict[str, Any]:
    """``{"value", "numerator", "denominator"}`` — no floor: value None where the denominator is 0 or missing."""
    r = lambda v: None if v is None else round(float(v), nd)  # noqa: E731
    return {"value": None if num is None or not den else round(num / den, nd), "numerator": r(num), "denominator": r(den)}


def time_vs_unguided(runs: Sequence[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per law, the time each person took to their goal ÷ the time the same person (map, profile, person) took
    without guidance (the ``unguided`` law), over the people who reached it under both: ``{"people", "median",
    "p90", "max", "missed"}`` (``missed``: reached unguided, not under this law). {} without unguided runs."""
    out: dict[str, dict[str, Any]] = {}
    if not any(r["controller"] == "unguided" for r in runs):
        return out

    def key(r: dict[str, Any]) -> tuple[Any, ...]:
        return r.get("map"), r["profile"], int(r.get("person", 0))

    alone = {key(r): r for r in runs if r["controller"] == "unguided" and r["goal_reached"] and r.get("goal_time_s")}
    for c in sorted({r["controller"] for r in runs} - {"unguided"}):
        mine = [r for r in runs if r["controller"] == c and key(r) in alone]
        q = np.array([r["goal_time_s"] / alone[key(r)]["goal_time_s"] for r in mine if r["goal_reached"]], float)
        out[c] = {"people": len(q), "missed": sum(not r["goal_reached"] for r in mine),
                  **({"median": round(float(np.median(q)), 3), "p90": round(float(np.percentile(q, 90)), 3),
                      "max": round(float(q.max()), 3)} if len(q) else {"median": None, "p90": None, "max": None})}
    return out


def summary(runs: Sequence[dict[str, Any]], *, loc_sq: Sequence[tuple[float, int]] | None = None) -> dict[str, Any]:
    """The study's numbers over runs (dicts of :func:`run_metrics`); every intervention is over each run's scored
    interval (from its first classified window, for every controller).

    - ``intervention_ratio_ours_vs_baseline_compliant``: mean intervention fraction of the
      behavioural law over the compliant profiles (diligent, alternative) ÷ the baseline's
      (``intervention_ratio_compliant``: the same with its raw numerator and denominator);
      ``intervention_ratio_rough``: the same for the ``rough`` profile, reported beside the pool.
    - ``deviating_vs_diligent_intervention_ours``: intervention fraction of ``deviating`` ÷
      that of ``diligent`` with the behavioural law — no floor: None where diligent is 0
      (``deviating_vs_diligent``: value, numerator, denominator).
    - ``goal_reached_fraction``: per controller, the share of runs that reached the goal.
    - ``localisation_rms_m``: RMS position error pooled over every run.
    - ``graded_lambda_by_profile``: ours, mean share of guiding time with 0.1 < λ < 0.9; ``max_torque_step_nm``.
    - ``goal_time_vs_unguided`` (with ``unguided`` runs): how much longer each law's people took to their goal than
      the same people alone (:func:`time_vs_unguided`).
    """

    ours_c, base_c, ratio_c = _compliant(runs)
    dev = _interventions(runs, "behavioural", ["deviating"])
    dil = _interventions(runs, "behavioural", ["diligent"])
    dvd = ratio(dev, dil, 3)
    ctrls = sorted({r["controller"] for r in runs})
    grf: dict[str, float] = {}
    for ctrl in ctrls:
        rs = [r for r in runs if r["controller"] == ctrl]
        grf[ctrl] = round(sum(bool(r["goal_reached"]) for r in rs) / len(rs), 3)
    if loc_sq:
        tot = sum(n for _, n in loc_sq)
        loc = round(math.sqrt(sum(s for s, _ in loc_sq) / tot), 4) if tot else None
    else:
        vals = [r["localisation_rms_m"] for r in runs if r.get("localisation_rms_m") is not None]
        loc = round(float(np.sqrt(np.mean(np.square(vals)))), 4) if vals else None
    out: dict[str, Any] = {
        "intervention_ratio_ours_vs_baseline_compliant": ratio_c,
        "intervention_ratio_compliant": ratio(ours_c, base_c),
        **{f"intervention_ratio_{p}": ratio(_interventions(runs, "behavioural", [p]), _interventions(runs, "baseline", [p]))
           for p in ("rough", "track") if any(r["profile"] == p for r in runs)},
        "deviating_vs_diligent_intervention_ours": dvd["value"],
        "deviating_vs_diligent": dvd,
        "goal_reached_fraction": grf,
        "localisation_rms_m": loc,
        "intervention_compliant": {"behavioural": None if ours_c is None else round(ours_c, 4),
                                   "baseline": None if base_c is None else round(base_c, 4)},  # fmt: skip
        "collisions": int(sum(r["collisions"] for r in runs)),
        **{f"{k}_ours": round(float(sum(r.get(k, 0.0) for r in runs if r["controller"] == "behavioural")), 2)
           for k in ("danger_zone_s", "disengaged_in_danger_s")},
    }
    people = sorted({int(r.get("person", 0)) for r in runs})
    if len(people) > 1:  # a population (``humanav demo --people``): each person's own ratio
        out["people"] = len(people)
        out["intervention_ratio_by_person"] = [_compliant([r for r in runs if int(r.get("person", 0)) == k])[2]
                                               for k in people]  # fmt: skip
    by_profile: dict[str, dict[str, float]] = {}
    for p in dict.fromkeys(r["profile"] for r in runs):
        means = {c: _interventions(runs, c, [p]) for c in ctrls}
        by_profile[p] = {c: round(v, 4) for c, v in means.items() if v is not None}
    out["intervention_by_profile"] = by_profile
    out["graded_lambda_by_profile"] = {
        p: None if (v := _mean(r.get("graded_fraction") for r in runs if r["controller"] == "behavioural" and r["profile"] == p))
        is None else round(v, 4) for p in by_profile}  # fmt: skip
    out["max_torque_step_nm"] = {c: max((r["max_torque_step_nm"] for r in runs if r["controller"] == c
                                         and r.get("max_torque_step_nm") is not None), default=None) for c in ctrls}  # fmt: skip
    if any(r["controller"] == "unguided" for r in runs):
        out["goal_time_vs_unguided"] = time_vs_unguided(runs)
    out["pre_window_s_mean"] = round(float(np.mean([r["pre_window_s"] for r in runs])), 2) if runs else None
    crowd = [r for r in runs if "pedestrians" in r]
    if crowd:  # runs among other people (``humanav demo --scenario``)
        gaps = [r["min_pedestrian_gap_m"] for r in crowd if r["min_pedestrian_gap_m"] is not None]
        rj = [r["max_rejoin_m"] for r in crowd]
        out["pedestrian"] = {
            "runs": len(crowd),
            "pedestrian_collisions": int(sum(r["pedestrian_collisions"] for r in crowd)),
            "pedestrian_collisions_standing": int(sum(r.get("pedestrian_collisions_standing", 0) for r in crowd)),
            "wall_collisions": int(sum(r["collisions"] for r in crowd)),
            "min_gap_m": round(min(gaps), 3) if gaps else None,
            "min_crossing_gap_m": min((r["min_crossing_gap_m"] for r in crowd if r.get("min_crossing_gap_m") is not None),
                                      default=None),
            "max_rejoin_m": None if not rj or any(v is None for v in rj) else round(max(rj), 2),
            "runs_never_rejoined": sum(1 for v in rj if v is None),
            "goal_reached": sum(bool(r["goal_reached"]) for r in crowd),
            "runs_with_detour": sum(1 for r in crowd if r.get("detour_s", 0) > 0),
            "runs_blocked": sum(1 for r in crowd if r.get("blocked_s", 0) > 0),
            "intervention_fraction_mean": None if not crowd else round(float(np.mean(
                [r["intervention_fraction"] or 0.0 for r in crowd])), 4),
        }  # fmt: skip
    out["goals"] = goal_checks(runs, out)
    return out


def goal_checks(runs: Sequence[dict[str, Any]], s: dict[str, Any]) -> dict[str, bool | None]:
    """The issue's goals as booleans (None = not measured in these runs)."""

    def every(ctrl: str, prof: str, ok: Callable[[dict[str, Any]], bool]) -> bool | None:
        """Whether ``ok`` holds for every run of ``prof`` with ``ctrl`` (all people); None = no run."""
        rs = [r for r in runs if r["controller"] == ctrl and r["profile"] == prof]
        return None if not rs else all(ok(r) for r in rs)

    ratio = s["intervention_ratio_ours_vs_baseline_compliant"]
    dvd = s["deviating_vs_diligent"]
    ped = s.get("pedestrian")
    crowd = {} if not ped else {
        "no_pedestrian_collisions": ped["pedestrian_collisions"] == 0,
        "no_wall_collisions_among_people": ped["wall_collisions"] == 0,
        "min_crossing_gap_ge_0.5": None if ped["min_crossing_gap_m"] is None else ped["min_crossing_gap_m"] >= 0.5,
        "rejoin_within_3m": ped["max_rejoin_m"] is not None and ped["max_rejoin_m"] <= 3.0,
    }  # fmt: skip
    return {**crowd,
        "ratio_le_0.2": None if ratio is None else ratio <= 0.2,
        # deviating ≥ 3 × diligent (with diligent 0: any deviating intervention at all), no floor
        "deviating_vs_diligent_ge_3": None if dvd["numerator"] is None or dvd["denominator"] is None
        else dvd["numerator"] > 0 and dvd["numerator"] >= 3.0 * dvd["denominator"],
        "yielding_deviating_reaches_goal": every("behavioural", "deviating", lambda r: bool(r["goal_reached"])),
        "forcing_disengages_outside_danger": every("behavioural", "forcing",
                                                   lambda r: r["disengagements"] > 0 and r["disengaged_in_danger_s"] == 0.0),
        # the exception, where some run of ours entered a danger zone: guidance never disengaged there
        "guidance_kept_in_danger_zones": None if not s.get("danger_zone_s_ours") else s["disengaged_in_danger_s_ours"] == 0.0,
        "no_collisions": s["collisions"] == 0,
        "localisation_rms_le_0.10": None if s["localisation_rms_m"] is None else s["localisation_rms_m"] <= 0.10,
    }


TABLE_COLUMNS = (
    ("profile", "profile", "{}"), ("controller", "controller", "{}"), ("goal", "goal_reached", "{}"),
    ("t_goal[s]", "goal_time_s", "{:.1f}"), ("interv", "intervention_fraction", "{:.3f}"),
    ("rms τ[Nm]", "rms_torque_nm", "{:.2f}"), ("max dev[m]", "max_route_distance_m", "{:.2f}"),
    ("diseng", "disengagements", "{}"), ("coll", "collisions", "{}"), ("loc rms[m]", "localisation_rms_m", "{:.3f}"),
)  # fmt: skip
PEDESTRIAN_COLUMNS = (
    ("min gap[m]", "min_pedestrian_gap_m", "{:.2f}"), ("ped coll", "pedestrian_collisions", "{}"),
    ("rejoin[m]", "max_rejoin_m", "{:.2f}"), ("detour[s]", "detour_s", "{:.1f}"), ("blocked[s]", "blocked_s", "{:.1f}"),
)  # fmt: skip


def table(runs: Sequence[dict[str, Any]]) -> str:
    """A fixed-width table of the runs (stdout summary)."""
    cols = TABLE_COLUMNS
    if any("pedestrians" in r for r in runs):  # among other people
        cols = (*cols, *PEDESTRIAN_COLUMNS)
    if any(r.get("person", 0) for r in runs):  # a population: which person
        cols = (("person", "person", "{}"), *cols)
    rows = [[h for h, _, _ in cols]]
    for r in runs:
        row = []
        for _, k, fmt in cols:
            v = r.get(k)
            row.append("-" if v is None else (("yes" if v else "no") if isinstance(v, bool) else fmt.format(v)))
        rows.append(row)
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)
