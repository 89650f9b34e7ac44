"""The demo's run planning (services/demo/plan.py): profiles × controllers per map, the map's extra demo
profiles, people, refusals."""

import pytest

from services.demo.plan import DEFAULT_PROFILES, DemoError, controller_overrides, plan_specs
from shared.settings import load_settings


def plan(maps=("cross",), **kw):
    return plan_specs(list(maps), load_settings(), **kw)


def test_default_runs_and_the_atriums_danger_zone_profile():
    cross = plan()
    assert [(r.profile, r.controller) for r in cross[:2]] == [("diligent", "behavioural"), ("diligent", "baseline")]
    assert {r.profile for r in cross} == set(DEFAULT_PROFILES) and len(cross) == 2 * len(DEFAULT_PROFILES)
    atrium = plan(["povo2Atrium"])
    assert {r.profile for r in atrium} == {*DEFAULT_PROFILES, "reckless"}
    assert all("extra_profiles" not in r.scenario for r in atrium)
    # profiles given explicitly: exactly those
    only = plan(["povo2Atrium"], profiles=["forcing"], controllers=["behavioural"])
    assert [(r.profile, r.controller) for r in only] == [("forcing", "behavioural")]


def test_people_repeat_every_run_with_the_next_seed():
    pop = plan(people=3, seed=5)
    assert len(pop) == 3 * 2 * len(DEFAULT_PROFILES)
    assert sorted({(r.person, r.scenario["seed"]) for r in pop}) == [(0, 5), (1, 6), (2, 7)]
    labels = [r.label for r in pop]
    assert len(set(labels)) == len(labels) and labels[0] == "cross/diligent/behavioural"
    assert pop[-1].label == "cross/forcing/baseline/p2"
    for bad in (0, 51):
        with pytest.raises(DemoError, match="--people"):
            plan(people=bad)


def test_unknown_profile_or_controller_is_refused():
    with pytest.raises(DemoError, match="unknown profile"):
        plan(profiles=["nobody"])
    with pytest.raises(DemoError, match="unknown controller"):
        plan(controllers=["pid"])


def test_overrides_replace_the_maps_scenario_and_a_map_without_one_needs_them():
    (r,) = plan(profiles=["diligent"], controllers=["behavioural"], start=[4.0, 10.0, 0.0], goal="north")
    assert r.scenario["start"] == [4.0, 10.0, 0.0] and r.scenario["goal"] == "north"
    assert r.scenario["wrong_goal"] == [15.5, 10.0]  # the cross map's own, not overridden
    with pytest.raises(DemoError, match="no demo scenario"):
        plan(["square"])


def test_the_baseline_law_steers_without_the_classifier():
    assert controller_overrides("behavioural") == {"law": "behavioural"}
    assert controller_overrides("baseline") == {"law": "baseline", "safe_behaviour": "max_lambda"}


def test_a_scenario_puts_people_in_every_run_and_each_person_meets_them_at_other_times():
    from services.demo.plan import SCENARIO_CONTROLLERS, SCENARIO_PROFILES

    runs = plan(["cross", "povo2Atrium"], scenario="crossing", people=3)
    assert {(r.profile, r.controller) for r in runs} == {(p, c) for p in SCENARIO_PROFILES for c in SCENARIO_CONTROLLERS}
    assert all(len(r.scenario["pedestrians"]) == 1 and r.scenario["pedestrians"][0]["id"] == "p1" for r in runs)
    by_person = {(r.map, r.person): r.scenario["pedestrians"][0]["t_s"] for r in runs}
    assert by_person[("cross", 0)] != by_person[("cross", 1)] != by_person[("cross", 2)]
    assert len({r.scenario["pedestrians"][0]["t_s"] for r in runs if r.map == "cross" and r.person == 1}) == 1  # same people
    crowd = plan(scenario="crowd", profiles=["diligent"], controllers=["baseline"])
    assert [p["id"] for p in crowd[0].scenario["pedestrians"]] == ["p1", "thor", "ethucy"] and crowd[0].controller == "baseline"
    with pytest.raises(DemoError, match="unknown scenario"):
        plan(scenario="stampede")
    with pytest.raises(DemoError, match="no people for map"):
        plan(["square"], scenario="crossing", start=[2.0, 2.0, 0.0], goal=[10.0, 10.0])
