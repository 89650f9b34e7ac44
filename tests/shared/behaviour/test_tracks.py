"""Track files (t,x,y CSV) → arrays, with errors naming file and line; a track through the classifier."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from shared.behaviour.dataset import clothoid_path
from shared.behaviour.tracks import TrackError, classify_track, read_track_csv
from tests.factories import FakeModel


def _write(tmp_path: Path, body: str, name: str = "track.csv") -> Path:
    p = tmp_path / name
    p.write_text(body, encoding="utf-8")
    return p


def test_reads_columns_as_float_arrays(tmp_path: Path) -> None:
    p = _write(tmp_path, "\ufeff T , x ,Y\n0,1,2\n\n0.5,1.5,2.5\n1e0,-1,3\n")
    t, x, y = read_track_csv(p)
    assert t.dtype == x.dtype == y.dtype == np.float64
    assert t.tolist() == [0.0, 0.5, 1.0] and x.tolist() == [1.0, 1.5, -1.0] and y.tolist() == [2.0, 2.5, 3.0]


@pytest.mark.parametrize(
    "body, line, reason",
    [
        ("", 1, "empty file"),
        ("time,x,y\n0,0,0\n1,1,0\n", 1, "header must be 't,x,y'"),
        ("0,0,0\n1,1,0\n", 1, "header must be 't,x,y'"),
        ("t,x,y\n0,0,0\n0.1,abc,0\n", 3, "not a number"),
        ("t,x,y\n0,0,0\n0.1,1\n", 3, "expected 3 values"),
        ("t,x,y\n0,0,0\n0.1,nan,0\n", 3, "non-finite"),
        ("t,x,y\n0,0,0\n1,1,0\n1,2,0\n", 4, "does not increase"),
        ("t,x,y\n0,0,0\n2,1,0\n1,2,0\n", 4, "does not increase"),
        ("t,x,y\n0,0,0\n", 2, "at least 2"),
        ("t,x,y\n", 1, "at least 2"),
    ],
)
def test_errors_name_file_line_and_reason(tmp_path: Path, body: str, line: int, reason: str) -> None:
    p = _write(tmp_path, body)
    with pytest.raises(TrackError) as ei:
        read_track_csv(p)
    err = ei.value
    assert err.file == str(p) and err.line == line and reason in err.reason
    assert str(err).startswith(f"{p}:{line}: ")


def test_whole_file_errors_have_no_line(tmp_path: Path) -> None:
    with pytest.raises(TrackError, match="no such file") as ei:
        read_track_csv(tmp_path / "missing.csv")
    assert ei.value.line is None and str(ei.value) == f"{tmp_path / 'missing.csv'}: no such file"
    bad = tmp_path / "latin1.csv"
    bad.write_bytes("t,x,y\n0,0,0\n1,1,0 é\n".encode("latin-1"))
    with pytest.raises(TrackError, match="not a UTF-8 text file") as ei:
        read_track_csv(bad)
    assert ei.value.line is None


def test_min_points(tmp_path: Path) -> None:
    one = _write(tmp_path, "t,x,y\n0,0,0\n")
    assert [a.tolist() for a in read_track_csv(one, min_points=1)] == [[0.0], [0.0], [0.0]]
    assert all(len(a) == 0 for a in read_track_csv(_write(tmp_path, "t,x,y\n", "empty.csv"), min_points=0))
    with pytest.raises(TrackError, match="at least 3"):
        read_track_csv(_write(tmp_path, "t,x,y\n0,0,0\n1,1,0\n", "two.csv"), min_points=3)


def test_classify_track_one_entry_per_window() -> None:
    p = clothoid_path([(2.0, 0, 0), (4.0, 0.5, 0.5)], ds=0.01)
    k = np.arange(0, len(p.s), 10)  # 10 cm apart
    t = k * 0.1
    clf = FakeModel()
    clf.ds = 0.1
    entries = classify_track(clf, t, p.x[k], p.y[k])
    assert len(entries) > 10
    assert set(entries[0]) == {"t", "s", "x", "y", "p_left", "p_right", "p_straight"}
    assert [e["t"] for e in entries] == sorted(e["t"] for e in entries)
    assert all(abs(e["p_left"] + e["p_right"] + e["p_straight"] - 1) < 1e-5 for e in entries)
    assert max(e["p_left"] for e in entries) > 0.9  # the left turn is seen as one
    assert classify_track(clf, t[:3], p.x[k][:3], p.y[k][:3]) == []  # too short for a window
