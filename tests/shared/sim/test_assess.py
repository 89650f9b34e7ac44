"""humanav assess: recorded walks through the guidance, open loop (shared/sim/assess.py)."""

from __future__ import annotations

import numpy as np
import pytest

from shared.behaviour.classifier import load_model
from shared.behaviour.tracks import write_track_csv
from shared.bmap.cache import bmap_for
from shared.maps.loading import load_map
from shared.planning.paths import plan_path
from shared.settings import load_settings
from shared.sim.assess import (
    AssessError,
    RecordedTrack,
    assess_files,
    assess_track,
    score,
    summarise,
    walker_motion,
)

START, GOAL, WRONG = (4.0, 10.0), (10.0, 16.0), (15.5, 10.0)  # cross map: west arm → north arm; east = a wrong exit


@pytest.fixture(scope="module")
def cross():
    fmap = load_map("cross")
    model = load_model("default")
    bmap, origin = bmap_for(fmap, model)
    assert origin == "shipped"
    return fmap, model, bmap, load_settings()


def walk(fmap, goal, speed=0.6, rate_hz=2.5) -> RecordedTrack:
    """A person who walks the planned route exactly, sampled like THÖR (2.5 Hz)."""
    p = plan_path(fmap, START, goal)
    s = np.arange(0.0, p.s[-1], speed / rate_hz)
    return RecordedTrack("walk", s / speed, np.interp(s, p.s, p.x), np.interp(s, p.s, p.y))


def test_a_person_on_the_route_gets_near_zero_torque_from_every_controller(cross) -> None:
    fmap, model, bmap, s = cross
    r = assess_track(walk(fmap, GOAL), fmap=fmap, bmap=bmap, model=model, settings=s, goal=GOAL)  # the route's own goal
    assert r["windows"] > 10 and r["assessed_s"] > 5
    for law, c in r["controllers"].items():
        assert c["intervention"] <= 0.1, (law, c)  # fixed-lambda feels the 2.5 Hz reconstruction a little
    assert r["controllers"]["behavioural"]["intervention"] == 0.0
    assert r["controllers"]["baseline"]["intervention"] == 0.0


def test_a_person_heading_for_a_wrong_exit_is_corrected_by_ours(cross) -> None:
    fmap, model, bmap, s = cross
    r = assess_track(walk(fmap, WRONG), fmap=fmap, bmap=bmap, model=model, settings=s, goal=GOAL)
    assert r["controllers"]["behavioural"]["intervention"] > 0.3
    own = assess_track(walk(fmap, WRONG), fmap=fmap, bmap=bmap, model=model, settings=s)  # its own goal: left alone
    assert own["controllers"]["behavioural"]["intervention"] < 0.05


def test_the_interval_before_the_first_window_is_scored_for_no_controller() -> None:
    t = np.arange(0.0, 10.0, 0.5)
    torque = np.zeros((len(t), 2))
    torque[t < 3.0] = 5.0  # e.g. a baseline pushing before any window exists
    scored = t >= 3.0
    mode = ["guiding"] * len(t)
    got = score(t, torque, np.ones(len(t)), mode, scored, threshold=0.5, pre_window_s=3.0)
    assert got["intervention"] == 0.0 and got["degraded_s"] == 3.0  # would be 0.3 if the prefix were scored
    everything = score(t, torque, np.ones(len(t)), mode, np.ones(len(t), bool), threshold=0.5, pre_window_s=0.0)
    assert everything["intervention"] == pytest.approx(0.3)


def test_every_controller_is_scored_over_the_same_interval(cross) -> None:
    fmap, model, bmap, s = cross
    tr = walk(fmap, WRONG)
    r = assess_track(tr, fmap=fmap, bmap=bmap, model=model, settings=s, goal=GOAL, keep_traces=True)
    first = r["_traces"]["confidences"][0][0]
    assert r["pre_window_s"] == pytest.approx(first - tr.t[0], abs=1e-3)
    assert r["assessed_s"] == pytest.approx(tr.t[-1] - first, abs=0.05)
    # the baseline pushes before the first window (it needs none): that time is not in its score
    base = np.asarray(r["_traces"]["laws"]["baseline"].torque)
    motion = r["_traces"]["motion"]
    assert np.abs(base[motion.t < first]).max() > 0.5


def test_walker_motion_follows_the_track(cross) -> None:
    fmap, *_ = cross
    tr = walk(fmap, GOAL)
    m = walker_motion(tr)
    assert np.allclose(np.diff(m.t), 0.02)
    p = plan_path(fmap, START, GOAL)
    th_true = np.interp(0.6 * (m.t - m.t[0]), p.s, np.unwrap(p.theta))
    assert np.quantile(np.abs(np.angle(np.exp(1j * (m.theta - th_true)))), 0.9) < 0.01
    assert np.abs(m.alpha_left).max() <= 1.2


def bad(tmp_path, name, text):
    f = tmp_path / name
    f.write_text(text, encoding="utf-8")
    return str(f)


def test_bad_tracks_are_named_with_their_line_and_the_others_still_assessed(cross, tmp_path) -> None:
    fmap, model, bmap, s = cross
    good = str(write_track_csv(tmp_path / "good.csv", *(lambda w: (w.t, w.x, w.y))(walk(fmap, GOAL))))
    files = [
        bad(tmp_path, "noheader.csv", "0,4,10\n1,5,10\n"),
        bad(tmp_path, "backwards.csv", "t,x,y\n0,4,10\n1,5,10\n0.5,6,10\n"),
        bad(tmp_path, "one.csv", "t,x,y\n0,4,10\n"),
        bad(tmp_path, "outside.csv", "t,x,y\n0,4,10\n1,5,10\n2,50,10\n"),
        bad(tmp_path, "inwall.csv", "t,x,y\n0,2,2\n1,3,3\n"),
        good,
    ]
    res = assess_files(files, fmap=fmap, bmap=bmap, model=model, settings=s)
    errs = {r["file"].rsplit("/", 1)[-1]: r.get("error", "") for r in res["tracks"]}
    assert "noheader.csv:1: header must be 't,x,y'" in errs["noheader.csv"]
    assert "backwards.csv:4: time 0.5 does not increase" in errs["backwards.csv"]
    assert "at least 2" in errs["one.csv"]
    assert "outside.csv:4:" in errs["outside.csv"] and "outside map 'cross'" in errs["outside.csv"]
    assert "inwall.csv:2:" in errs["inwall.csv"] and "wall" in errs["inwall.csv"]
    assert errs["good.csv"] == "" and res["summary"]["assessed"] == 1 and res["summary"]["errors"] == 5


def test_a_goal_in_a_wall_or_an_unknown_controller_is_refused(cross, tmp_path) -> None:
    fmap, model, bmap, s = cross
    f = str(write_track_csv(tmp_path / "a.csv", [0, 1, 2], [4, 5, 6], [10, 10, 10]))
    with pytest.raises(AssessError, match=r"goal \(2, 2\) is inside a wall"):
        assess_files([f], fmap=fmap, bmap=bmap, model=model, settings=s, goal=(2.0, 2.0))
    with pytest.raises(AssessError, match="unknown controller 'magic'"):
        assess_files([f], fmap=fmap, bmap=bmap, model=model, settings=s, laws=("magic",))


def test_summary_ratios_keep_their_raw_numerator_and_denominator() -> None:
    rows = [{"file": "a", "assessed_s": 10.0, "controllers": {
        "behavioural": {"intervention": 0.0, "intervention_at": {"0.25": 0.0, "0.5": 0.0, "1": 0.0}, "mean_abs_torque_nm": 0.0,
                        "lambda_mean": 0.0, "graded_fraction": 0.0, "max_torque_step_nm": 0.0, "degraded_s": 1.0},
        "baseline": {"intervention": 0.0, "intervention_at": {"0.25": 0.0, "0.5": 0.0, "1": 0.0}, "mean_abs_torque_nm": 0.0,
                     "lambda_mean": 1.0, "graded_fraction": 0.0, "max_torque_step_nm": 0.0, "degraded_s": 1.0}}}]  # fmt: skip
    s = summarise(rows, ("behavioural", "baseline"))
    assert s["ratio_behavioural_vs_baseline"] == {"value": None, "numerator": 0.0, "denominator": 0.0}
