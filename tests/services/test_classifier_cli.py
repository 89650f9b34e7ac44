"""humanav train / eval / classify-track / bench infer / bench pedestrians."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from services.cli import main
from shared.behaviour.dataset import clothoid_path


def _csv(path: Path, p, hz: float = 10.0, speed: float = 1.0) -> Path:
    s = np.arange(0.0, p.s[-1], speed / hz)
    idx = np.round(s / (p.s[1] - p.s[0])).astype(int)
    with path.open("w") as fh:
        fh.write("t,x,y\n")
        for k, i in enumerate(idx):
            fh.write(f"{k / hz:.3f},{p.x[i]:.4f},{p.y[i]:.4f}\n")
    return path


def _last_json(out: str):
    return json.loads(out.strip().splitlines()[-1])


def test_classify_track_one_and_many(tmp_path: Path, capsys) -> None:
    left = _csv(tmp_path / "left.csv", clothoid_path([(2.0, 0, 0), (4.0, 0.5, 0.5)], ds=0.01))
    right = _csv(tmp_path / "right.csv", clothoid_path([(2.0, 0, 0), (4.0, -0.5, -0.5)], ds=0.01, theta0=1.0), hz=2.5)
    assert main(["classify-track", str(left), "--json"]) == 0
    entries = _last_json(capsys.readouterr().out)
    assert isinstance(entries, list) and len(entries) > 10
    assert set(entries[0]) == {"t", "s", "x", "y", "p_left", "p_right", "p_straight"}
    turning = [e for e in entries if e["s"] > 3.0]
    assert turning and all(e["p_left"] > 0.5 for e in turning)
    assert all(abs(e["p_left"] + e["p_right"] + e["p_straight"] - 1) < 1e-5 for e in entries)
    assert main(["classify-track", str(left), str(right), "--json", "--model", "default"]) == 0
    res = _last_json(capsys.readouterr().out)
    assert set(res) == {str(left), str(right)}
    assert res[str(right)] and max(e["p_right"] for e in res[str(right)]) > 0.9
    assert main(["classify-track", str(left)]) == 0
    assert "windows" in capsys.readouterr().out


@pytest.mark.parametrize(
    "body, reason",
    [
        ("", "header"),
        ("time,x,y\n0,0,0\n", "header"),
        ("t,x,y\n0,0,0\n0.1,abc,0\n", ":3: not a number"),
        ("t,x,y\n0,0,0\n0.1,1\n", ":3: expected 3 values"),
        ("t,x,y\n0,0,0\n0,1,0\n", ":3: time"),
        ("t,x,y\n0,0,0\n0.1,inf,0\n", ":3: non-finite"),
    ],
)
def test_bad_csv_exits_2(tmp_path: Path, capsys, body: str, reason: str) -> None:
    f = tmp_path / "bad.csv"
    f.write_text(body)
    assert main(["classify-track", str(f), "--json"]) == 2
    err = capsys.readouterr().err
    assert "bad.csv" in err and reason in err


def test_missing_file_and_model(tmp_path: Path, capsys) -> None:
    assert main(["classify-track", str(tmp_path / "nope.csv")]) == 2
    assert "no such file" in capsys.readouterr().err
    f = _csv(tmp_path / "ok.csv", clothoid_path([(3.0, 0, 0)], ds=0.01))
    assert main(["classify-track", str(f), "--model", "no-such-model"]) == 2
    assert "no model" in capsys.readouterr().err


def test_bench_infer_json(capsys) -> None:
    assert main(["bench", "infer", "--json", "--singles", "200", "--batch", "5000"]) == 0
    res = _last_json(capsys.readouterr().out)
    assert {"single_us_p50", "single_us_p99", "batch_windows_per_s"} <= set(res)
    assert res["single_us_p50"] > 0 and res["batch_windows_per_s"] > 0


def test_eval_json_on_fresh_paths(capsys) -> None:
    assert main(["eval", "--seed", "5", "--paths", "12", "--workers", "1", "--json"]) == 0
    res = _last_json(capsys.readouterr().out)
    assert list(res)[:4] == ["accuracy", "rmse", "confusion", "label_protocol"]
    assert set(res["accuracy"]) == {"left", "right", "straight", "average"}
    assert set(res["rmse"]) == {"x", "y", "cos", "sin", "kappa"}
    assert res["label_protocol"] == "geometric" and res["accuracy"]["average"] > 0.9
    assert main(["eval", "--seed", "5", "--paths", "12", "--workers", "1", "--labels", "paper", "--json"]) == 0
    assert _last_json(capsys.readouterr().out)["label_protocol"] == "paper"


def test_eval_refuses_a_training_seed(monkeypatch, capsys) -> None:
    import shared.behaviour.pipeline as pipeline

    monkeypatch.setattr(pipeline, "EVAL_NS", "train")  # simulate a collision with the training namespace
    assert main(["eval", "--seed", "0", "--paths", "3", "--json"]) == 2
    assert "trained on" in capsys.readouterr().err


def test_tiny_train_writes_a_loadable_model(tmp_path: Path, capsys) -> None:
    out = tmp_path / "tiny"
    rc = main(["train", "--out", str(out), "--paths", "30", "--epochs", "1", "--workers", "1", "--no-cache", "--json"])
    assert rc == 0
    res = _last_json(capsys.readouterr().out)
    assert res["model"] == str(out) and res["seconds"]["total"] > 0
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["train_seeds"]["path_seeds"] and meta["map"] == "cross" and meta["label_protocol"] == "geometric"
    assert meta["training_set_hash"] == res["training_set_hash"]
    from shared.behaviour.classifier import load_model

    assert load_model(out).classify(np.zeros((2, 5, 12), np.float32))[0].shape == (2, 3)


@pytest.mark.slow
def test_calibrate_reports_ece_with_the_ambiguous_band_and_writes_the_temperature(tmp_path, capsys) -> None:
    import shutil

    from shared.settings import REPO_ROOT

    model = tmp_path / "m"
    shutil.copytree(REPO_ROOT / "models" / "default", model)
    assert main(["calibrate", "--model", str(model), "--fit", "synthetic", "--paths", "60", "--eval-paths", "60",
                 "--write", "--json"]) == 0  # fmt: skip
    rep = _last_json(capsys.readouterr().out)
    ev = rep["sets"]["synthetic_eval"]
    assert ev["ambiguous_windows"] > 0 and 0 <= ev["ece_calibrated"] <= 1 and ev["fitted_on"] is False
    assert rep["sets"]["synthetic_calibration"]["fitted_on"] is True
    meta = json.loads((model / "metadata.json").read_text())
    assert meta["temperature"] == rep["temperature"] > 0 and meta["calibration"]["fit"] == "synthetic"
