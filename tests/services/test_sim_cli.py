"""``humanav demo`` run planning: profiles × controllers per map, the map's extra demo profiles."""

import argparse

import pytest

from services.cli import CLIError
from services.cli.sim_cli import DEFAULT_PROFILES, _plan_specs
from shared.settings import load_settings


def args(**kw):
    base = dict(map="cross", profiles=None, controllers="behavioural,baseline", start=None, goal=None, wrong_goal=None,
                seed=0, people=1)  # fmt: skip
    base.update(kw)
    return argparse.Namespace(**base)


def test_default_runs_and_the_atriums_danger_zone_profile():
    s = load_settings()
    cross = _plan_specs(args(), s)
    assert [(r.profile, r.controller) for r in cross[:2]] == [("diligent", "behavioural"), ("diligent", "baseline")]
    assert {r.profile for r in cross} == set(DEFAULT_PROFILES) and len(cross) == 2 * len(DEFAULT_PROFILES)
    atrium = _plan_specs(args(map="povo2Atrium"), s)
    assert {r.profile for r in atrium} == {*DEFAULT_PROFILES, "reckless"}
    assert all("extra_profiles" not in r.scenario for r in atrium)
    # profiles given explicitly: exactly those
    only = _plan_specs(args(map="povo2Atrium", profiles="forcing", controllers="behavioural"), s)
    assert [(r.profile, r.controller) for r in only] == [("forcing", "behavioural")]


def test_people_repeat_every_run_with_the_next_seed():
    s = load_settings()
    pop = _plan_specs(args(people=3, seed=5), s)
    assert len(pop) == 3 * 2 * len(DEFAULT_PROFILES)
    assert sorted({(r.person, r.scenario["seed"]) for r in pop}) == [(0, 5), (1, 6), (2, 7)]
    labels = [r.label for r in pop]
    assert len(set(labels)) == len(labels) and labels[0] == "cross/diligent/behavioural"
    assert pop[-1].label == "cross/forcing/baseline/p2"
    for bad in (0, 51):
        with pytest.raises(CLIError, match="--people"):
            _plan_specs(args(people=bad), s)


def test_unknown_profile_or_controller_is_refused():
    s = load_settings()
    with pytest.raises(CLIError, match="unknown profile"):
        _plan_specs(args(profiles="nobody"), s)
    with pytest.raises(CLIError, match="unknown controller"):
        _plan_specs(args(controllers="pid"), s)


@pytest.mark.slow
def test_in_process_demo_guides_the_deviating_person_and_leaves_the_diligent_alone(tmp_path):
    import json
    import subprocess
    import sys
    from pathlib import Path

    repo = Path(__file__).resolve().parents[2]
    cmd = [sys.executable, "-m", "services.cli", "demo", "--in-process", "--map", "cross", "--profiles",
           "diligent,deviating", "--controllers", "behavioural", "--out", str(tmp_path), "--no-plots", "--json"]  # fmt: skip
    p = subprocess.run(cmd, cwd=repo, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    result = json.loads(p.stdout.strip().splitlines()[-1])
    runs = {r["profile"]: r for r in result["runs"]}
    assert runs["diligent"]["goal_reached"] and runs["diligent"]["intervention_fraction"] < 0.05
    assert runs["deviating"]["goal_reached"] and runs["deviating"]["collisions"] == 0
    assert runs["deviating"]["intervention_fraction"] > 3 * max(runs["diligent"]["intervention_fraction"], 0.01)
    assert runs["deviating"]["mission_via"] == "in-process" and runs["deviating"]["localisation_rms_m"] is None
    assert result["summary"]["goals"]["deviating_vs_diligent_ge_3"] is True
    assert (tmp_path / "metrics.json").is_file()
