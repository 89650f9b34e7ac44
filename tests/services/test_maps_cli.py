"""humanav paths / bench paths / bench prm."""

from __future__ import annotations

import json

import numpy as np

from services.cli import main
from shared.planning.sampling import PathSet


def test_paths_writes_loadable_npz_and_png(tmp_path, capsys) -> None:
    out, png = tmp_path / "p.npz", tmp_path / "p.png"
    rc = main(["paths", "--map", "cross", "--count", "9", "--seed", "1", "--out", str(out),
               "--plot", str(png), "--workers", "1", "--rotations", "0,180"])
    assert rc == 0
    ps = PathSet.load(out)
    assert len(ps) == 9 and np.bincount(ps.labels).tolist() == [3, 3, 3]
    assert ps.meta["protocol"] == "cross" and ps.meta["seed"] == 1
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000


def test_random_protocol_on_a_map_file(tmp_path) -> None:
    txt = tmp_path / "room.txt"
    # txt maps: every block is an obstacle; the free space is their bounding box minus them
    blocks = [((0, 0), (1, 0), (1, 1), (0, 1)), ((9, 7), (10, 7), (10, 8), (9, 8)), ((4, 3), (6, 3), (6, 5), (4, 5))]
    txt.write_text("".join("5\n" + "".join(f"{x} {y}\n" for x, y in (*b, b[0])) for b in blocks))
    out = tmp_path / "r.npz"
    assert main(["paths", "--map", str(txt), "--count", "5", "--out", str(out), "--workers", "1"]) == 0
    ps = PathSet.load(out)
    assert len(ps) == 5 and (ps.labels == -1).all() and ps.meta["protocol"] == "random"


def test_bench_paths_json(capsys) -> None:
    assert main(["bench", "paths", "--map", "cross", "--count", "12", "--workers", "1", "--json"]) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for k in ("paths_per_s", "collision_free_fraction", "max_kappa_jump", "workers", "dropped"):
        assert k in res
    assert res["collision_free_fraction"] == 1.0 and res["max_kappa_jump"] < 1e-6 and res["workers"] == 1


def test_bench_prm_json(capsys) -> None:
    assert main(["bench", "prm", "--map", "povo2Atrium", "--repeat", "1", "--json"]) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res["nodes"] > 100 and res["edges"] > res["nodes"] and res["components"] >= 1 and res["build_s"] > 0


def test_user_errors_exit_2(tmp_path, capsys) -> None:
    assert main(["paths", "--map", "nowhere.txt", "--out", str(tmp_path / "x.npz")]) == 2
    assert "no map file" in capsys.readouterr().err
    assert main(["paths", "--map", "cross", "--count", "0", "--out", str(tmp_path / "x.npz")]) == 2
    assert main(["paths", "--map", "cross", "--count", "3", "--rotations", "45", "--out", str(tmp_path / "x.npz")]) == 2


def test_paths_prints_the_import_report(tmp_path, capsys) -> None:
    txt = tmp_path / "room.txt"
    blocks = [((0, 0), (1, 0), (1, 1), (0, 1)), ((9, 7), (10, 7), (10, 8), (9, 8)), ((4, 3), (6, 3), (6, 5), (4, 5))]
    txt.write_text("".join("5\n" + "".join(f"{x} {y}\n" for x, y in b) + f"{b[0][0]} {b[0][1] + 2e-6}\n"
                           for b in blocks))  # every ring 2 µm short of closing
    assert main(["paths", "--map", str(txt), "--count", "3", "--out", str(tmp_path / "r.npz"), "--workers", "1"]) == 0
    assert "map room: 3 rings read (polygon-text); 3 closed within 0.001 m (largest gap 2e-06 m)" in capsys.readouterr().err
