"""``humanav demo`` (services/cli/sim_cli.py): the arguments reach services.demo; a user error exits 2; the
in-process demo end to end (the run planning itself: tests/services/demo/test_plan.py)."""

import pytest

from services.cli import main


@pytest.mark.parametrize(("argv", "message"), [
    (["--profiles", "nobody"], "unknown profile 'nobody'"),
    (["--controllers", "pid"], "unknown controller 'pid'"),
    (["--people", "0"], "--people must be 1"),
    (["--map", "square"], "has no demo scenario"),
])  # fmt: skip
def test_a_demo_that_cannot_run_is_a_user_error(argv, message, tmp_path, capsys):
    assert main(["demo", "--in-process", "--out", str(tmp_path), *argv]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "metrics.json").exists()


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


@pytest.mark.slow
def test_in_process_crossing_demo_measures_the_walker_among_people_and_plots_them(tmp_path):
    import json
    import subprocess
    import sys
    from pathlib import Path

    repo = Path(__file__).resolve().parents[2]
    cmd = [sys.executable, "-m", "services.cli", "demo", "--in-process", "--scenario", "crossing", "--map",
           "cross,povo2Atrium", "--profiles", "diligent", "--out", str(tmp_path), "--json"]  # fmt: skip
    p = subprocess.run(cmd, cwd=repo, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    result = json.loads(p.stdout.strip().splitlines()[-1])
    for r in result["runs"]:
        assert r["controller"] == "behavioural" and [q["id"] for q in r["pedestrians"]] == ["p1"], r
        assert r["goal_reached"] and r["collisions"] == 0 and r["pedestrian_collisions"] == 0, r
        assert r["min_crossing_gap_m"] is not None and r["min_crossing_gap_m"] > 0.0 and r["max_rejoin_m"] is not None
        assert r["obstacles_max"] >= 1 and r["detour_s"] + r["blocked_s"] > 0  # perception saw them; the guidance acted
    ped = result["summary"]["pedestrian"]
    assert ped["runs"] == 2 and ped["pedestrian_collisions"] == 0 and "min_crossing_gap_ge_0.5" in result["summary"]["goals"]
    assert (tmp_path / "crossing_cross.png").is_file() and (tmp_path / "crossing_povo2Atrium.png").is_file()


def test_an_unknown_scenario_is_a_user_error(tmp_path, capsys):
    assert main(["demo", "--in-process", "--out", str(tmp_path), "--scenario", "stampede"]) == 2
    assert "unknown scenario 'stampede'; known: crossing, crowd" in capsys.readouterr().err
