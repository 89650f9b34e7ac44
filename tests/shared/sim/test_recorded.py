"""Recorded people as inputs: data sets → t,x,y track files, open floor maps, wrong goals."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared.behaviour.tracks import read_track_csv
from shared.maps.loading import read_map
from shared.sim.assess import RecordedTrack
from shared.sim.recorded import RecordedError, import_tracks, open_floor_map, stops, walks, wrong_goals


def test_eth_ucy_import_writes_tracks_and_an_open_floor_around_them(tmp_path) -> None:
    src = tmp_path / "scene.txt"
    rows = [f"{f * 10}\t1\t{f * 0.5:.2f}\t0.0" for f in range(20)] + [f"{f * 10}\t2\t0.0\t{f * 0.1:.2f}" for f in range(5)]
    src.write_text("\n".join(rows) + "\n")
    r = import_tracks(src, "eth-ucy", tmp_path / "out", min_length_m=4.0, margin_m=2.0)
    assert [p.name for p in r.tracks] == ["scene_1.csv"] and r.skipped_short == 1
    t, x, _y = read_track_csv(r.tracks[0])
    assert t[1] - t[0] == pytest.approx(0.4) and x[-1] == pytest.approx(9.5)
    fmap = read_map(r.map_path)
    assert fmap.bounds == pytest.approx((-2.0, -2.0, 11.5, 2.4)) and not fmap.obstacles


def test_thor_import_drops_repeated_times(tmp_path) -> None:
    src = tmp_path / "thor.csv"
    src.write_text("0.0,7,0,0,0,0\n0.4,7,1,0,1,0\n0.4,7,1,0,1,0\n0.8,7,2.5,0,1,0\n1.2,7,4.5,0,1,0\n")
    r = import_tracks(src, "thor", tmp_path / "o")
    t, x, _ = read_track_csv(r.tracks[0])
    assert t.tolist() == [0.0, 0.4, 0.8, 1.2] and r.map_path is None


def test_unknown_format_and_bad_files_are_clear_errors(tmp_path) -> None:
    with pytest.raises(RecordedError, match="unknown track format"):
        import_tracks(tmp_path / "x", "csv", tmp_path)
    (tmp_path / "bad.txt").write_text("1 2 x 4\n")
    with pytest.raises(RecordedError, match="bad.txt:1"):
        import_tracks(tmp_path / "bad.txt", "eth-ucy", tmp_path / "o")
    with pytest.raises(RecordedError):
        open_floor_map("x", np.zeros(0), np.zeros(0))


def _out_stop_back(stop_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """5 m east at 1 m/s (2.5 Hz), standing (jitter 5 cm) for ``stop_s``, 5 m back north-west."""
    go = np.arange(0.0, 5.0, 0.4)
    t1 = np.arange(0.0, stop_s, 0.4)
    x = np.concatenate([go, 5.0 + 0.05 * np.sin(t1), 5.0 - go * 0.7])
    y = np.concatenate([0.0 * go, 0.05 * np.cos(t1), go * 0.7])
    return np.arange(len(x)) * 0.4, x, y


def test_a_stop_cuts_a_track_into_the_walks_before_and_after_it() -> None:
    t, x, y = _out_stop_back(3.0)
    (i, j), = stops(t, x, y, 2.0)
    assert t[j] - t[i] >= 3.0 and math.hypot(x[i] - 5.0, y[i]) < 0.3 and math.hypot(x[j] - x[i], y[j] - y[i]) <= 0.3
    (t1, x1, _), (t2, x2, y2) = walks(t, x, y, 2.0)
    assert x1[0] == 0.0 and x1[-1] == pytest.approx(x[i]) and t2[0] == t[j]  # the standing still is in neither
    assert x2[-1] == pytest.approx(x[-1]) and y2[-1] == pytest.approx(y[-1])
    # a shorter pause is no stop (a person slowing down is still walking), nor is walking slowly
    assert stops(*_out_stop_back(0.8), 2.0) == [] and stops(np.arange(50) * 0.4, np.arange(50) * 0.1, np.zeros(50), 2.0) == []


def test_import_split_at_stops_writes_each_walk_long_enough(tmp_path) -> None:
    t, x, y = _out_stop_back(3.0)
    src = tmp_path / "thor.csv"
    rows = [f"{a:.1f},7,{b:.3f},{c:.3f},1,0" for a, b, c in zip(t, x, y, strict=True)]
    rows += [f"{a * 0.4:.1f},8,{a * 0.5:.2f},1,1,0" for a in range(20)]  # 9.5 m without a stop: one whole track
    src.write_text("\n".join(rows) + "\n")
    whole = import_tracks(src, "thor", tmp_path / "whole")
    assert [p.name for p in whole.tracks] == ["thor_7.csv", "thor_8.csv"] and whole.stops == 0
    r = import_tracks(src, "thor", tmp_path / "split", split_stops_s=2.0)
    assert [p.name for p in r.tracks] == ["thor_7_w1.csv", "thor_7_w2.csv", "thor_8.csv"]
    assert (r.split_tracks, r.stops, r.skipped_short) == (1, 1, 0)
    assert read_track_csv(r.tracks[1])[1][-1] == pytest.approx(x[-1])
    r = import_tracks(src, "thor", tmp_path / "long", split_stops_s=2.0, min_length_m=6.0)  # each walk 4.8 / 5 m: too short
    assert [p.name for p in r.tracks] == ["thor_8.csv"] and r.skipped_short == 2
    with pytest.raises(RecordedError, match="stop_radius_m"):
        import_tracks(src, "thor", tmp_path / "bad", split_stops_s=2.0, stop_radius_m=0.0)


def line(name, x0, y0, x1, y1):
    return RecordedTrack(name, np.array([0.0, 10.0]), np.array([x0, x1]), np.array([y0, y1]))


def test_wrong_goal_is_another_tracks_end_far_and_off_direction() -> None:
    a = line("a", 0, 0, 10, 0)  # east
    b = line("b", 0, 1, 10, 1.5)  # ends 1.5 m from a's end: too close, and the same direction
    c = line("c", 5, 5, 0, 10)  # ends north-west of a's start: 135° off a's direction
    g = wrong_goals([a, b, c], seed=0)
    assert g[0] == (0.0, 10.0)
    d = math.degrees(abs(math.atan2(10 - 1, 0 - 0) - math.atan2(0.5, 10)))
    assert g[1] == (0.0, 10.0) and d >= 60
    assert g[2] is not None and g[2] in ((10.0, 0.0), (10.0, 1.5))
    assert wrong_goals([a], seed=0) == [None]
