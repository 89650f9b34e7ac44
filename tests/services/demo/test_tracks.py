"""Closed loop with recorded people: ``humanav demo --tracks`` planning and an in-process run on the cross map."""

from __future__ import annotations

import numpy as np
import pytest

from services.demo.plan import DemoError, plan_track_specs
from shared.behaviour.tracks import write_track_csv
from shared.settings import load_settings
from tests.factories import KIT


def _track(tmp_path, name="walk.csv"):
    a = np.linspace(0.0, 1.0, 50)
    x, y = 4.0 + 6.0 * np.sin(a * np.pi / 2), 10.0 + 6.0 * (1 - np.cos(a * np.pi / 2))
    return str(write_track_csv(tmp_path / name, a * 20.0, x, y))


def test_each_track_file_is_one_person_per_controller(tmp_path) -> None:
    files = [_track(tmp_path, "a.csv"), _track(tmp_path, "b.csv")]
    specs = plan_track_specs("cross", files, load_settings(), controllers=["behavioural", "fixed-lambda"])
    assert [(s.person, s.controller) for s in specs] == [(0, "behavioural"), (0, "fixed-lambda"), (1, "behavioural"),
                                                          (1, "fixed-lambda")]  # fmt: skip
    sc = specs[0].scenario
    assert sc["profile"] == "track" and len(sc["track"]) > 50 and sc["goal"] == pytest.approx(sc["track"][-1], abs=1e-3)
    assert sc["start"][2] == pytest.approx(0.0, abs=0.2)  # heading along the walk: east


def test_a_long_walk_gets_time_in_proportion_to_the_persons_own_and_timeout_overrides_it(tmp_path) -> None:
    from services.demo.plan import RunSpec, run_time_limit

    s = load_settings()
    short = str(write_track_csv(tmp_path / "short.csv", np.linspace(0, 5, 20), np.linspace(4, 7, 20), np.full(20, 10.0)))
    sc = plan_track_specs("cross", [short], s, controllers=["behavioural"])[0].scenario
    assert 3.0 / 0.6 < sc["alone_s"] < 12.0 and sc["timeout_s"] == s.sim.mission_timeout_s  # 3 m alone: the floor
    spec = plan_track_specs("cross", [_track(tmp_path)], s, controllers=["behavioural"])[0]  # a 9.4 m curve
    length = float(np.hypot(np.diff(spec.scenario["track"], axis=0)[:, 0], np.diff(spec.scenario["track"], axis=0)[:, 1]).sum())
    alone = spec.scenario["alone_s"]  # slower than the straight speed: they start from standing and slow in the curve
    assert length / 0.6 < alone < 2.0 * length / 0.6
    assert spec.scenario["timeout_s"] == pytest.approx(s.sim.track_time_factor * alone, abs=0.05)
    assert spec.scenario["timeout_s"] > s.sim.mission_timeout_s
    assert run_time_limit(spec, {"timeout": 40.0, "timeout_given": False}) == spec.scenario["timeout_s"]
    assert run_time_limit(spec, {"timeout": 12.0, "timeout_given": True}) == 12.0  # --timeout
    plain = RunSpec("cross", "diligent", "behavioural", {"start": [0, 0], "goal": [1, 1]})
    assert run_time_limit(plain, {"timeout": 40.0, "timeout_given": False}) == 40.0


def test_bad_track_files_and_controllers_are_demo_errors(tmp_path) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("t,x,y\n0,4,10\n")
    with pytest.raises(DemoError, match="bad.csv"):
        plan_track_specs("cross", [str(bad)], load_settings())
    with pytest.raises(DemoError, match="unknown controller"):
        plan_track_specs("cross", [_track(tmp_path)], load_settings(), controllers=["magic"])


@pytest.mark.slow
def test_a_track_person_reaches_their_goal_with_our_guidance_in_process(tmp_path) -> None:
    from services.demo.runner import run_demo

    specs = plan_track_specs("cross", [_track(tmp_path)], load_settings(), controllers=["behavioural", "baseline", "unguided"])
    res = run_demo(specs, load_settings(), tmp_path / "out", in_process=True, plots=False, say=lambda m: None)
    assert res is not None and res["summary"]["runs_failed"] == 0
    ours = next(r for r in res["runs"] if r["controller"] == "behavioural")
    assert ours["goal_reached"] and ours["collisions"] == 0 and ours["intervention_fraction"] < 0.2
    alone = next(r for r in res["runs"] if r["controller"] == "unguided")  # the same person without any torque
    assert alone["goal_reached"] and alone["intervention_fraction"] == 0.0 and alone["max_torque_nm"] == 0.0
    # the time limit's yardstick, simulated when the runs were planned, is this very run's time to the goal
    assert specs[0].scenario["alone_s"] == pytest.approx(alone["goal_time_s"], abs=0.02)
    assert "intervention_ratio_track" in res["summary"]


@pytest.mark.skipif(not (KIT / "data/pedestrians/thor3/thor3_map.yaml").is_file(), reason="kit's THÖR3 room not present")
def test_a_walk_out_of_a_nook_the_walker_does_not_fit_is_skipped_for_every_controller(tmp_path) -> None:
    """THÖR3: a person walked out of the nook at (4.0, 8.8), whose exit is narrower than the walker's body: no
    controller gets that run, and it is listed with the reason; a walk the walker can make is planned."""
    room = str(KIT / "data/pedestrians/thor3/thor3_map.yaml")
    nook = write_track_csv(tmp_path / "nook.csv", np.linspace(0, 12, 30), np.linspace(3.995, 0.984, 30),
                           np.linspace(8.806, 4.166, 30))  # fmt: skip
    fine = write_track_csv(tmp_path / "fine.csv", np.linspace(0, 10, 30), np.linspace(-2.0, 2.0, 30), np.full(30, 0.5))
    skipped: list[dict[str, str]] = []
    specs = plan_track_specs(room, [str(nook), str(fine)], load_settings(), controllers=["behavioural", "baseline"],
                             skipped=skipped)  # fmt: skip
    assert [s.scenario["track_file"] for s in specs] == [str(fine)] * 2
    assert [s["file"] for s in skipped] == [str(nook)] and "does not fit" in skipped[0]["reason"]
