"""``humanav bmap build|show``, ``humanav route`` and ``humanav bench bmap`` (in-process)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from services.cli import main

REPO = Path(__file__).resolve().parents[2]
CROSS = str(REPO / "models" / "bmaps" / "cross.npz")


@pytest.fixture
def room_file(tmp_path: Path) -> Path:
    """A 7.4 × 3 m room (walls top and bottom) with a pillar, as a polygon-text map."""
    def block(pts: list[tuple[float, float]]) -> str:
        return f"{len(pts)}\n" + "".join(f"{x} {y}\n" for x, y in pts)

    pillar = [(3, 1), (4, 1), (4, 2), (3, 2), (3, 1)]
    wall = [(-0.2, -0.2), (7.2, -0.2), (7.2, 0), (-0.2, 0), (-0.2, -0.2)]
    p = tmp_path / "room.txt"
    p.write_text(block(pillar) + block(wall) + block([(-0.2, 3), (7.2, 3), (7.2, 3.2), (-0.2, 3.2), (-0.2, 3)]))
    return p


def test_route_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["route", "--bmap", CROSS, "--from", "1,10", "--to", "north", "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["map"] == "cross" and out["goal_name"] == "north" and out["goal"] == [10.0, 19.0]
    on = [c for c in out["cells"] if c["distance_cells"] == 0]
    assert on[0]["ix"] == 1 and on[0]["cls"] == "straight"
    assert {"ix", "iy", "cls", "theta", "kappa", "z", "support", "distance_cells"} <= set(on[0])
    assert any(c["cls"] == "left" for c in on)


def test_route_table_and_geojson(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    gj = tmp_path / "r.geojson"
    assert main(["route", "--map", "cross", "--from", "19,10", "--to", "1,10", "--geojson", str(gj)]) == 0
    out = capsys.readouterr().out
    assert "route (19.0, 10.0) -> (1.0, 10.0)" in out and "straight" in out
    feature = json.loads(gj.read_text())
    assert feature["geometry"]["type"] == "LineString"


@pytest.mark.parametrize(
    "to, kind", [("4,4", "in_wall"), ("40,4", "outside"), ("kitchen", "unknown_place"), ("1;2", "unknown_place")]
)
def test_route_errors(to: str, kind: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["route", "--bmap", CROSS, "--from", "1,10", "--to", to]) == 2
    err = capsys.readouterr().err
    assert f"[{kind}]" in err and "Traceback" not in err


def test_route_needs_a_bmap_or_map(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["route", "--from", "1,10", "--to", "north"]) == 2
    assert main(["route", "--bmap", str(tmp_path / "none.npz"), "--from", "1,10", "--to", "north"]) == 2
    assert main(["route", "--bmap", CROSS, "--from", "1", "--to", "north"]) == 2
    err = capsys.readouterr().err
    assert "--bmap" in err and "does not exist" in err and "X,Y" in err


def test_route_refuses_another_map(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["route", "--bmap", CROSS, "--map", "povo2Atrium", "--from", "1,1", "--to", "hall"]) == 2
    assert "built for map 'cross'" in capsys.readouterr().err


def test_show_png_with_route(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    png = tmp_path / "cross.png"
    assert main(["bmap", "show", CROSS, "--png", str(png), "--route", "1,10:north", "--json"]) == 0
    assert png.read_bytes()[:4] == b"\x89PNG"
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["map_name"] == "cross" and out["png"] == str(png)
    assert main(["bmap", "show", CROSS, "--png", str(png), "--route", "1,10"]) == 2


@pytest.mark.slow  # ≈ 30 s: two behavioural-map builds
def test_build_and_bench_on_a_small_map(room_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "room.npz"
    assert main(["bmap", "build", "--map", str(room_file), "--model", "default", "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out.is_file() and summary["file"] == str(out)
    assert summary["coverage"]["covered_fraction"] == 1.0 and summary["coverage"]["reachable_cells"] > 0
    assert main(["route", "--bmap", str(out), "--from", "0.5,0.5", "--to", "6.5,2.5", "--json"]) == 0
    route = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert route["route_cells"] >= 7
    assert main(["bench", "bmap", "--map", str(room_file), "--queries", "5", "--json"]) == 0
    bench = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for key in ("build_s", "paths", "cells", "covered_fraction", "route_query_ms_p99"):
        assert key in bench
    assert bench["covered_fraction"] == 1.0 and bench["route_queries"] + bench["route_failed"] == 5


def test_build_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bmap", "build", "--map", "nowhere", "--out", str(tmp_path / "x.npz")]) == 2
    assert main(["bmap", "build", "--map", "cross", "--model", "no-such-model", "--out", str(tmp_path / "x.npz")]) == 2
    err = capsys.readouterr().err
    assert "no map file" in err and "no model" in err


def test_build_reports_rings_closed_within_the_tolerance(room_file: Path, tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    cad = tmp_path / "cad.txt"  # the pillar's closing vertex 1 µm off, as CAD exports write it
    cad.write_text(room_file.read_text().replace("3 1\n", "3 1.000001\n", 2).replace("3 1.000001\n", "3 1\n", 1))
    assert "3 1.000001" in cad.read_text()
    out = tmp_path / "cad.npz"
    assert main(["bmap", "build", "--map", str(cad), "--model", "default", "--out", str(out), "--json"]) == 0
    captured = capsys.readouterr()
    assert "map cad: 3 rings read (polygon-text); 1 closed within 0.001 m (largest gap 1e-06 m)" in captured.err
    summary = json.loads(captured.out.strip().splitlines()[-1])
    assert summary["import_report"]["rings_closed"] == 1 and summary["import_report"]["tolerance_m"] == 0.001
    from shared.maps.loading import load_map

    assert summary["map_hash"] == load_map(room_file).content_hash()  # closed exactly: the map closed by hand
    cad.write_text(room_file.read_text().replace("3 1\n", "3 1.05\n", 2).replace("3 1.05\n", "3 1\n", 1))
    assert main(["bmap", "build", "--map", str(cad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "is not closed: its last vertex (3.0, 1.05) is 0.05 m from its first (3.0, 1.0)" in err
    assert "Traceback" not in err
