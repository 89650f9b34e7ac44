"""Rings as real exports give them (shared/maps/rings.py): closure tolerance, repeated vertices."""

from __future__ import annotations

import pytest

from shared.maps.model import MapError
from shared.maps.rings import RingTally

SQ = [(0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0), (0.0, 0.0)]


def test_a_closed_ring_is_returned_exactly_and_counted() -> None:
    t = RingTally(tolerance_m=0.001)
    assert t.clean(SQ, what="ring") == SQ
    rep = t.report("polygon-text")
    assert (rep.rings, rep.rings_closed, rep.duplicate_vertices, rep.notes) == (1, 0, 0, ())
    assert not rep.repaired and rep.tolerance_m == 0.001


def test_a_ring_closed_to_a_micrometre_is_closed_exactly() -> None:
    t = RingTally(tolerance_m=0.001)
    ring = [(324.196, -48.695541), (330.0, -48.695541), (330.0, -40.0), (324.196, -40.0), (324.196, -48.69554)]
    out = t.clean(ring, what="ring of the block at line 1395", where="line 1395")
    assert out[-1] == out[0] == (324.196, -48.695541) and out[1:-1] == ring[1:-1]
    rep = t.report("polygon-text")
    assert rep.rings_closed == 1 and rep.max_closure_gap_m == pytest.approx(1e-6, rel=1e-3) and rep.repaired
    assert rep.notes == ("line 1395: closed (gap 1e-06 m)",)


def test_a_ring_open_by_5_cm_is_an_error_that_names_the_gap_at_full_precision() -> None:
    t = RingTally(tolerance_m=0.001)
    ring = [(324.196, -48.695541), (330.0, -48.695541), (330.0, -40.0), (324.196, -40.0), (324.196, -48.745541)]
    with pytest.raises(MapError) as info:
        t.clean(ring, what="ring of the block at line 1395", file="FLOOR.txt", line=1404, hint=" (or the count)")
    msg = str(info.value)
    assert msg.startswith("FLOOR.txt:1404: ring of the block at line 1395 is not closed: ")
    assert "(324.196, -48.745541)" in msg and "(324.196, -48.695541)" in msg  # as written, not rounded
    assert "is 0.05 m from its first" in msg
    assert "settings.maps.ring_closure_tolerance_m = 0.001 m" in msg and msg.endswith("(or the count)")


def test_tolerance_zero_means_exact_and_the_bound_is_inclusive() -> None:
    ring = [*SQ[:-1], (0.0, 1e-6)]
    with pytest.raises(MapError, match="is 1e-06 m from its first"):
        RingTally(tolerance_m=0.0).clean(ring, what="r")
    assert RingTally(tolerance_m=1e-6).clean(ring, what="r")[-1] == (0.0, 0.0)


@pytest.mark.parametrize(
    ("ring", "merged"),
    [
        ([(0.0, 0.0), (2.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0), (0.0, 0.0)], 1),  # zero-length edge
        ([(0.0, 0.0), (2.0, 0.0), (2.0, 0.0004), (2.0, 2.0), (0.0, 2.0), (0.0, 0.0)], 1),  # shorter than 1 mm
        ([(0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0), (0.0, 0.0), (0.0, 0.0)], 1),  # closing vertex twice
        ([(0.0, 0.0), (0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0), (0.0, 0.0)], 1),  # first vertex twice
        ([(0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0), (0.0, 0.0), (0.0, 0.0), (0.0, 1e-6)], 2),  # thrice, the last 1 µm off
    ],
)
def test_repeated_vertices_are_merged_and_counted(ring: list[tuple[float, float]], merged: int) -> None:
    t = RingTally(tolerance_m=0.001)
    out = t.clean(ring, what="r", where="feature #3")
    assert out == SQ
    assert t.duplicates == merged and f"feature #3: {merged} duplicate vertices merged" in t.notes


def test_a_ring_that_collapses_when_merged_names_the_tolerance() -> None:
    ring = [(0.0, 0.0), (0.0005, 0.0), (0.0005, 0.0005), (0.0, 0.0005), (0.0, 0.0)]
    with pytest.raises(MapError, match="fewer than 3 distinct corners once vertices closer than "
                                       "settings.maps.ring_closure_tolerance_m = 0.001 m are merged"):
        RingTally(tolerance_m=0.001).clean(ring, what="r")


def test_short_or_non_finite_rings_are_left_to_validate_ring() -> None:
    t = RingTally(tolerance_m=0.001)
    assert t.clean([(0, 0), (1, 0), (0, 0)], what="r") == [(0.0, 0.0), (1.0, 0.0), (0.0, 0.0)]
    nan = [(0.0, 0.0), (float("nan"), 0.0), (1.0, 1.0), (0.0, 0.5)]
    assert len(t.clean(nan, what="r")) == 4  # no closure verdict on NaN


def test_the_tolerance_comes_from_settings(monkeypatch: pytest.MonkeyPatch) -> None:
    from shared import settings

    assert RingTally().tolerance_m == 0.001
    monkeypatch.setenv("HUMANAV_MAPS__RING_CLOSURE_TOLERANCE_M", "0.06")
    settings.get_settings.cache_clear()
    try:
        assert RingTally().tolerance_m == 0.06
    finally:
        monkeypatch.delenv("HUMANAV_MAPS__RING_CLOSURE_TOLERANCE_M")
        settings.get_settings.cache_clear()
