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


MODES = ("idle", "guiding", "disengaged", "degraded")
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
                goal_tolerance_m: float = DEFAULT_GOAL_TOLERANCE_M) -> dict[str, Any]:  # fmt: skip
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
    out["max_route_distance_m"] = round(float(_route_distance(rec.route, tr[:, 1:3]).max()), 3) if len(tr) and len(rec.route) >= 2 else None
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
    if rec.notes:
        out["notes"] = list(rec.notes)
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
    out["pre_window_s_mean"] = round(float(np.mean([r["pre_window_s"] for r in runs])), 2) if runs else None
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
    return {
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


def table(runs: Sequence[dict[str, Any]]) -> str:
    """A fixed-width table of the runs (stdout summary)."""
    cols = TABLE_COLUMNS
    if any(r.get("person", 0) for r in runs):  # a population: which person
        cols = (("person", "person", "{}"), *TABLE_COLUMNS)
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
