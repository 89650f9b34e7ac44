"""Polygon text (shared/maps/polygon_text.py): sources, comments, rejections with file and line, limits, garbage."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from shared.maps.model import MapError
from shared.maps.polygon_text import read_polygon_txt
from tests.factories import FAST_HYPOTHESIS as FAST
from tests.factories import TWO_BLOCKS_TXT as TWO_BLOCKS
from tests.factories import only_map_error, txt_square

square = txt_square


def test_text_and_bytes_sources_and_comments() -> None:
    m = read_polygon_txt(TWO_BLOCKS, name="blocks")
    assert m.name == "blocks" and m.free_area == pytest.approx(49 - 8)
    assert not m.boundary_explicit
    crlf = ("# two blocks\r\n\r\n" + TWO_BLOCKS.replace("\n", "  # c\r\n")).encode()
    assert read_polygon_txt(crlf).obstacles == m.obstacles
    assert read_polygon_txt(TWO_BLOCKS).name == "unnamed"


def block(*rows: str) -> str:
    return "\n".join(rows) + "\n"


@pytest.mark.parametrize(
    ("text", "reason", "line"),
    [
        ("", "empty map", None),
        ("\n  \n# only a comment\n", "empty map", None),
        (block("5", "0 0", "0 1", "1 1", "1 0", "0 0.5"), "not closed", 6),
        (block("5", "0 0", "0 1", "1 1", "0 0"), "truncated file.*declares 5 vertices.*after 4", 5),
        (block("4", "0 0", "0 1", "1 1", "0 0", "0 5"), "expected a vertex count.*too few vertices", 6),
        (block("6", "0 0", "0 1", "1 1", "0 0", "5", "0 0"), "vertex count mismatch.*declares 6.*only 4", 6),
        (block("x"), "vertex count 'x' is not an integer", 1),
        (block("4.0"), "not an integer", 1),
        (block("0"), "must be positive, got 0", 1),
        (block("-3", "0 0"), "must be positive, got -3", 1),
        (block("3", "0 0", "0 1", "0 0"), "at least 4 vertices", 1),
        (block("4", "0 0", "0 a", "1 1", "0 0"), "non-numeric coordinate 'a'", 3),
        (block("4", "0 0", "0 1 2", "1 1", "0 0"), "expected a vertex 'x y', found 3 tokens", 3),
        (block("4", "0 0", "nan 1", "1 1", "0 0"), "not finite", 3),
        (block("4", "0 0", "inf 1", "1 1", "0 0"), "not finite", 3),
        (block("5", "0 0", "2 2", "2 0", "0 2", "0 0"), "self-intersecting", 1),
        (block("4", "0 0", "1 0", "2 0", "0 0"), "zero area", 1),
        (block("5 5"), "expected a vertex count", 1),
        (square(0, 0, 2), "no free space", None),
        (square(0, 0, 1) + square(4000, 0, 1), "max_extent_m", None),
    ],
)
def test_polygon_text_rejections(text: str, reason: str, line: int | None) -> None:
    with pytest.raises(MapError, match=reason) as info:
        read_polygon_txt(text)
    assert info.value.line == line
    if line is not None:
        assert f"line {line}" in str(info.value)


def test_polygon_file_errors_name_the_file(tmp_path: Path) -> None:
    p = tmp_path / "bad.txt"
    p.write_text(block("4", "0 0", "0 a", "1 1", "0 0"))
    with pytest.raises(MapError) as info:
        read_polygon_txt(p)
    assert str(info.value).startswith(f"{p}:3: non-numeric")
    with pytest.raises(MapError, match="no such file"):
        read_polygon_txt(tmp_path / "missing.txt")
    with pytest.raises(MapError, match="no such file"):
        read_polygon_txt(str(tmp_path / "missing.txt"))
    (tmp_path / "bin.txt").write_bytes(b"5\n\x00\x01")
    with pytest.raises(MapError, match="NUL"):
        read_polygon_txt(tmp_path / "bin.txt")
    with pytest.raises(MapError, match="not UTF-8"):
        read_polygon_txt(b"5\n\xff\xfe")


def test_max_vertices_is_checked_before_reading(monkeypatch: pytest.MonkeyPatch) -> None:
    from shared import settings

    monkeypatch.setenv("HUMANAV_MAPS__MAX_VERTICES", "8")
    settings.get_settings.cache_clear()
    try:
        with pytest.raises(MapError, match="max_vertices = 8") as info:
            read_polygon_txt(TWO_BLOCKS)
        assert info.value.line == 7
    finally:
        monkeypatch.delenv("HUMANAV_MAPS__MAX_VERTICES")
        settings.get_settings.cache_clear()


TOKENS = st.sampled_from(
    ["5", "4", "0", "-1", "3", "12", "0 0", "0 1", "1 1", "1 0", "2 2", "nan 0", "1e308 1e308", "x y", "1 2 3",
     "#c", "", " ", "\t", "1e-300 0", "9999999999999", "0.5 0.5", "\x00", "é"]
)  # fmt: skip


garbage_text = st.lists(TOKENS, max_size=40).map("\n".join)


@FAST
@given(st.binary(max_size=400))
def test_random_bytes_polygon_txt(data: bytes) -> None:
    only_map_error(read_polygon_txt, data)


@FAST
@given(garbage_text)
def test_random_token_text_polygon_txt(text: str) -> None:
    try:
        m = read_polygon_txt(text)
    except MapError:
        return
    assert m.free_area > 0  # a map that parses is complete and valid
    assert m.validate() is m


# ---------------------------------------------------------------------- real exports: closure to within rounding
def _rows(pts: list[tuple[float, float]] | list[str]) -> list[str]:
    return [p if isinstance(p, str) else f"{p[0]} {p[1]}" for p in pts]


def test_a_ring_closed_to_a_micrometre_imports_and_is_counted() -> None:
    exact = block("5", "0 0", "2 0", "2 2", "0 2", "0 0") + square(5, 5, 2)
    cad = block("5", "0 0", "2 0", "2 2", "0 2", "0 -0.000001") + square(5, 5, 2)
    m, ref = read_polygon_txt(cad), read_polygon_txt(exact)
    assert m == ref and m.content_hash() == ref.content_hash()  # closed exactly: the same map
    rep = m.import_report
    assert rep is not None and rep.source_format == "polygon-text"
    assert (rep.rings, rep.rings_closed, rep.duplicate_vertices) == (2, 1, 0)
    assert rep.max_closure_gap_m == pytest.approx(1e-6) and rep.notes == ("line 1: closed (gap 1e-06 m)",)
    assert "1 closed within 0.001 m (largest gap 1e-06 m)" in rep.summary()
    assert ref.import_report is not None and not ref.import_report.repaired


def test_a_ring_open_by_5_cm_is_an_error_naming_the_gap() -> None:
    text = square(5, 5, 2) + block("5", "324.196 -48.695541", "330 -48.695541", "330 -40", "324.196 -40",
                                   "324.196 -48.745541")  # fmt: skip
    with pytest.raises(MapError) as info:
        read_polygon_txt(text)
    assert info.value.line == 12
    assert info.value.reason == (
        "ring of the block at line 7 is not closed: its last vertex (324.196, -48.745541) is 0.05 m from its first "
        "(324.196, -48.695541), more than settings.maps.ring_closure_tolerance_m = 0.001 m; repeat the first vertex "
        "at the end (or the vertex count 5 is wrong)"
    )


def test_duplicate_and_repeated_closing_vertices_are_merged_or_named() -> None:
    dup = block("7", "0 0", "2 0", "2 0", "2 2", "0 2", "0 0", "0 0") + square(5, 5, 2)
    m = read_polygon_txt(dup)
    assert m.obstacles[0] == ((0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0), (0.0, 0.0))
    assert m.import_report is not None and m.import_report.duplicate_vertices == 2
    assert m == read_polygon_txt(TWO_BLOCKS)
    # the closing vertex written twice, but not counted: named, not "too few vertices?"
    with pytest.raises(MapError, match="found the closing vertex '0 0' of the block at line 1 again") as info:
        read_polygon_txt(block("5", "0 0", "2 0", "2 2", "0 2", "0 0", "0 0") + square(5, 5, 2))
    assert info.value.line == 7
    with pytest.raises(MapError, match="fewer than 3 distinct corners once vertices closer than"):
        read_polygon_txt(block("5", "0 0", "0.0002 0", "0.0002 0.0002", "0 0.0002", "0 0") + square(5, 5, 2))


def test_the_closure_tolerance_is_a_setting(monkeypatch: pytest.MonkeyPatch) -> None:
    from shared import settings

    micro = block("5", "0 0", "2 0", "2 2", "0 2", "0 0.000001") + square(5, 5, 2)
    five_cm = block("5", "0 0", "2 0", "2 2", "0 2", "0 0.05") + square(5, 5, 2)
    with pytest.raises(MapError, match="is 0.05 m from its first"):
        read_polygon_txt(five_cm)
    try:
        monkeypatch.setenv("HUMANAV_MAPS__RING_CLOSURE_TOLERANCE_M", "0")
        settings.get_settings.cache_clear()
        with pytest.raises(MapError, match="is 1e-06 m from its first.*tolerance_m = 0 m"):
            read_polygon_txt(micro)
        monkeypatch.setenv("HUMANAV_MAPS__RING_CLOSURE_TOLERANCE_M", "0.06")
        settings.get_settings.cache_clear()
        assert read_polygon_txt(five_cm).import_report.rings_closed == 1  # type: ignore[union-attr]
    finally:
        monkeypatch.delenv("HUMANAV_MAPS__RING_CLOSURE_TOLERANCE_M")
        settings.get_settings.cache_clear()
