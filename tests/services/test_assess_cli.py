"""humanav assess and humanav tracks import (the CLI around shared/sim/assess.py and shared/sim/recorded.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from services.cli import main
from shared.behaviour.tracks import write_track_csv
from shared.maps.loading import load_map
from shared.planning.paths import plan_path


def _walk(tmp_path, name, goal):
    p = plan_path(load_map("cross"), (4.0, 10.0), goal)
    s = np.arange(0.0, p.s[-1], 0.24)
    return str(write_track_csv(tmp_path / name, s / 0.6, np.interp(s, p.s, p.x), np.interp(s, p.s, p.y)))


def _last_json(out: str):
    return json.loads(out.strip().splitlines()[-1])


def test_assess_json_has_the_documented_shape_and_own_and_wrong_goals(tmp_path, capsys) -> None:
    a, b = _walk(tmp_path, "north.csv", (10.0, 16.0)), _walk(tmp_path, "south.csv", (10.0, 4.0))  # 90° apart
    assert main(["assess", "--map", "cross", a, b, "--goals", "own,wrong", "--json"]) == 0
    res = _last_json(capsys.readouterr().out)
    t = res["tracks"][0]
    assert set(t) >= {"file", "goal", "length_m", "assessed_s", "controllers"}
    assert set(t["controllers"]) == {"behavioural", "baseline", "fixed-lambda"}
    assert set(t["controllers"]["behavioural"]) >= {"intervention", "mean_abs_torque_nm", "lambda_mean", "degraded_s"}
    s = res["summary"]
    assert s["bmap"] == "shipped" and s["goals"] == "own,wrong" and s["threshold_nm"] == 0.5
    assert s["controllers"]["behavioural"]["intervention_mean"] < 0.05  # both walk to their own end
    w = s["wrong_vs_own"]["behavioural"]
    assert s["wrong_vs_own"]["tracks"] == 2 and w["numerator"] > 0.3 and w["numerator"] > 3 * w["denominator"]
    assert len(res["tracks_wrong_goal"]) == 2


def test_assess_goal_for_all_and_a_bad_file_exits_2_after_assessing_the_others(tmp_path, capsys) -> None:
    a = _walk(tmp_path, "north.csv", (10.0, 16.0))
    bad = tmp_path / "bad.csv"
    bad.write_text("x,y\n1,2\n")
    assert main(["assess", "--map", "cross", a, str(bad), "--goal", "15.5,10", "--controllers", "behavioural", "--json"]) == 2
    cap = capsys.readouterr()
    res = _last_json(cap.out)
    assert res["tracks"][0]["goal"] == [15.5, 10.0] and res["tracks"][0]["controllers"]["behavioural"]["intervention"] > 0.3
    assert "bad.csv:1: header must be 't,x,y'" in res["tracks"][1]["error"] and "bad.csv:1" in cap.err


@pytest.mark.parametrize("argv,msg", [
    (["--goal", "2,2"], "inside a wall"),
    (["--goal", "a,b"], "--goal must be X,Y"),
    (["--controllers", "magic"], "unknown controller"),
    (["--goals", "sometimes"], "--goals takes own, wrong"),
])  # fmt: skip
def test_assess_user_errors_exit_2_with_one_line(tmp_path, capsys, argv, msg) -> None:
    a = _walk(tmp_path, "north.csv", (10.0, 16.0))
    assert main(["assess", "--map", "cross", a, *argv]) == 2
    assert msg in capsys.readouterr().err


def test_tracks_import_then_assess_on_the_open_floor(tmp_path, capsys) -> None:
    src = tmp_path / "scene.txt"
    src.write_text("".join(f"{f * 10}\t1\t{f * 0.4:.2f}\t{0.02 * (f % 3):.2f}\n" for f in range(40)))
    assert main(["tracks", "import", str(src), "--format", "eth-ucy", "--out", str(tmp_path / "o")]) == 0
    assert "1 tracks ≥ 4 m" in capsys.readouterr().out
    geo = tmp_path / "o" / "scene_open.geojson"
    assert main(["assess", "--map", str(geo), str(tmp_path / "o" / "scene_1.csv"), "--controllers", "behavioural",
                 "--json"]) == 0  # fmt: skip
    res = _last_json(capsys.readouterr().out)
    assert res["summary"]["bmap"] in ("built", "cache") and res["summary"]["assessed"] == 1
