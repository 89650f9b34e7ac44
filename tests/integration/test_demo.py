"""End to end through every process: ``humanav demo`` with the diligent person on the cross map."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.integration, pytest.mark.slow]


def test_demo_diligent_reaches_goal_through_all_processes(tmp_path):
    out = tmp_path / "demo"
    cmd = [sys.executable, "-m", "services.cli", "demo", "--map", "cross", "--profiles", "diligent",
           "--controllers", "behavioural", "--parallel", "1", "--start", "4,10,0", "--goal", "10,15.5",
           "--timeout", "30", "--out", str(out), "--json"]  # fmt: skip
    p = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=150)
    assert p.stdout.strip(), p.stderr[-3000:]
    result = json.loads(p.stdout.strip().splitlines()[-1])
    (run,) = result["runs"]
    assert "error" not in run, run
    assert run["goal_reached"] and run["collisions"] == 0, (run, p.stderr[-2000:])
    assert run["localisation_rms_m"] is not None and run["localisation_rms_m"] <= 0.10
    assert run["duration_s"] > 5 and run["max_route_distance_m"] is not None
    assert (out / "metrics.json").is_file() and (out / "trajectories_cross.png").is_file()
    assert (out / "torque_cross.png").is_file() and (out / "confidence_cross.png").is_file()
    assert p.returncode == 0, p.stderr[-2000:]


def test_demo_crossing_a_person_through_all_processes(tmp_path):
    """perception (sim source) → obstacles → controller (detour / no safe detour) → motor bridge, with the
    simulated person crossing in front of the walker."""
    out = tmp_path / "crossing"
    cmd = [sys.executable, "-m", "services.cli", "demo", "--scenario", "crossing", "--map", "cross", "--profiles",
           "diligent", "--parallel", "1", "--timeout", "35", "--out", str(out), "--json"]  # fmt: skip
    p = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=200)
    assert p.stdout.strip(), p.stderr[-3000:]
    result = json.loads(p.stdout.strip().splitlines()[-1])
    (run,) = result["runs"]
    assert "error" not in run, run
    assert run["goal_reached"] and run["collisions"] == 0 and run["pedestrian_collisions"] == 0, (run, p.stderr[-2000:])
    (ped,) = run["pedestrians"]
    assert ped["id"] == "p1" and ped["role"] == "crossing" and ped["min_gap_m"] is not None and ped["min_gap_m"] > 0.0
    assert run["obstacles_max"] >= 1, "the controller never kept an obstacle from perception"
    assert run["detour_s"] + run["blocked_s"] > 0 and run["max_rejoin_m"] is not None
    assert (out / "crossing_cross.png").is_file() and p.returncode == 0, p.stderr[-2000:]


KIT_ROOM = REPO.parent / "shared" / "data" / "pedestrians" / "thor3" / "thor3_map.yaml"


@pytest.mark.skipif(not KIT_ROOM.is_file(), reason="kit's THÖR3 room not present")
def test_demo_on_a_map_file_sends_the_destination_through_the_api(tmp_path):
    """A map the API does not ship (the kit's THÖR3 room, ROS yaml + pgm) is uploaded and its behavioural map
    built through the API before the runs, so a recorded person's destination goes ``POST /robots/…/destination``
    like a user's, not on the bus."""
    track = tmp_path / "walk.csv"
    track.write_text("t,x,y\n" + "".join(f"{0.4 * i:.1f},{-2.0 + 0.2 * i:.2f},0.5\n" for i in range(26)))
    out = tmp_path / "room"
    cmd = [sys.executable, "-m", "services.cli", "demo", "--map", str(KIT_ROOM), "--tracks", str(track),
           "--controllers", "behavioural", "--parallel", "1", "--out", str(out), "--no-plots", "--json"]  # fmt: skip
    p = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert p.stdout.strip(), p.stderr[-3000:]
    result = json.loads(p.stdout.strip().splitlines()[-1])
    (run,) = result["runs"]
    assert "error" not in run, run
    assert run["mission_via"] == "api" and not run.get("notes"), (run, p.stderr[-2000:])
    assert "notes" not in result["summary"], result["summary"]
    assert run["goal_reached"] and run["collisions"] == 0, (run, p.stderr[-2000:])
    assert p.returncode == 0, p.stderr[-2000:]
