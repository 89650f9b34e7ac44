"""ETH/UCY reader and the reconstruction + classifier evaluation on pedestrian tracks."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from shared.behaviour.classifier import load_model
from shared.behaviour.dataset import clothoid_path
from shared.behaviour.pedestrians import (
    PedestrianDataError,
    RawPolyline,
    evaluate_file,
    raw_heading_change,
    read_tracks,
    segments,
    thin,
)
from tests.factories import KIT_PEDESTRIANS

DATA = KIT_PEDESTRIANS / "eth_ucy"


def _write_track(fh, pid: int, p, speed: float = 1.2, frame0: int = 0) -> None:
    s = np.arange(0.0, p.s[-1], speed * 0.4)
    idx = np.round(s / (p.s[1] - p.s[0])).astype(int)
    for k, i in enumerate(idx):
        fh.write(f"{frame0 + 10 * k}\t{pid}.0\t{p.x[i]:.4f}\t{p.y[i]:.4f}\n")


@pytest.fixture()
def synthetic_file(tmp_path: Path) -> Path:
    f = tmp_path / "synthetic.txt"
    with f.open("w") as fh:
        _write_track(fh, 1, clothoid_path([(4.0, 0, 0), (1.0, 0, 0.6), (2.0, 0.6, 0.6), (1.0, 0.6, 0), (4.0, 0, 0)], ds=0.01))
        legs = [(4.0, 0, 0), (1.0, 0, -0.6), (2.0, -0.6, -0.6), (1.0, -0.6, 0), (4.0, 0, 0)]
        _write_track(fh, 2, clothoid_path(legs, ds=0.01, theta0=2.0))
        _write_track(fh, 3, clothoid_path([(12.0, 0, 0)], ds=0.01, theta0=-1.0))
    return f


def test_read_tracks_groups_and_sorts(tmp_path: Path) -> None:
    f = tmp_path / "a.txt"
    f.write_text("20\t2.0\t1.0\t1.0\n0\t1.0\t0.0\t0.0\n10\t1.0\t0.5\t0.0\n0\t2.0\t0.0\t1.0\n")
    tr = read_tracks(f)
    assert [t.pid for t in tr] == [1, 2]
    np.testing.assert_allclose(tr[0].t, [0.0, 0.4])
    np.testing.assert_allclose(tr[1].x, [0.0, 1.0])


@pytest.mark.parametrize("text", ["1\t2\t3\n", "a\t1\t2\t3\n", "0\t1\tnan\t2\n"])
def test_malformed_file(tmp_path: Path, text: str) -> None:
    f = tmp_path / "bad.txt"
    f.write_text("0\t1\t0\t0\n" + text)
    with pytest.raises(PedestrianDataError, match=r"bad.txt:2"):
        read_tracks(f)


def test_segments_and_thinning() -> None:
    from shared.behaviour.pedestrians import Track

    tr = Track("d", 1, np.array([0, 0.4, 0.8, 5.0, 5.4]), np.array([0, 0.5, 0.52, 0.9, 1.4]), np.zeros(5))
    segs = segments(tr, max_gap=2.0, max_dt=2.0)
    assert [len(s[0]) for s in segs] == [3, 2]
    assert thin(np.array([0, 0.5, 0.52, 1.0]), np.zeros(4), 0.05).tolist() == [0, 1, 3]


def test_raw_heading_change_of_a_corner() -> None:
    poly = RawPolyline(np.array([0.0, 1, 2, 2, 2]), np.array([0.0, 0, 0, 1, 2]))
    d = raw_heading_change(poly, np.array([0.2, 1.0]), np.array([1.2, 3.5]), 0.3)
    assert abs(d[0]) < 1e-9 and d[1] == pytest.approx(np.pi / 2)


def test_synthetic_pedestrians_agree(synthetic_file: Path) -> None:
    clf = load_model("default")
    r = evaluate_file(synthetic_file, clf)
    assert r["tracks"] == 3 and r["windows"] > 30
    assert r["raw_counts"]["left"] > 0 and r["raw_counts"]["right"] > 0 and r["raw_counts"]["straight"] > 0
    assert r["agreement"] > 0.9, r


@pytest.mark.skipif(not DATA.is_dir(), reason="../shared reference data not available")
def test_real_eth_ucy_file() -> None:
    f = DATA / "uni_examples.txt"
    tracks = read_tracks(f)
    assert len(tracks) > 10
    r = evaluate_file(f, load_model("default"))
    assert r["scored"] > 500
    assert r["agreement"] > 0.85  # measured 0.998 with the shipped model
