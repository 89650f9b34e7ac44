"""Byte sources, size limits and the MapError-only guard (shared/maps/sources.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

from shared.maps.model import MapError
from shared.maps.sources import MAX_TEXT_BYTES, decode_text, guard, load_json, looks_like_path, text_source


def test_text_source_tells_paths_from_content(tmp_path: Path) -> None:
    p = tmp_path / "floor.v2.txt"
    p.write_text("hello", encoding="utf-8")
    assert text_source(p) == ("hello", str(p), "floor")
    assert text_source(str(p)) == ("hello", str(p), "floor")
    assert text_source("4\n0 0\n") == ("4\n0 0\n", None, "unnamed")
    assert text_source(b"\xef\xbb\xbfbom") == ("bom", None, "unnamed")  # a UTF-8 BOM is dropped
    assert looks_like_path("maps/floor.txt") and not looks_like_path("4\n0 0") and not looks_like_path("  ")
    with pytest.raises(MapError, match="expected a path, text or bytes, got int"):
        text_source(5)  # type: ignore[arg-type]


def test_decode_text_names_the_line_of_bad_bytes() -> None:
    with pytest.raises(MapError, match="not UTF-8") as info:
        decode_text(b"4\n0 0\n\xff 1\n", "f.txt")
    assert (info.value.file, info.value.line) == ("f.txt", 3)
    with pytest.raises(MapError, match="NUL") as info:
        decode_text(b"4\n\x00", None)
    assert info.value.line == 2
    with pytest.raises(MapError, match="byte limit"):
        decode_text(b" " * (MAX_TEXT_BYTES + 1), None)


def test_load_json_refuses_nan_and_reports_the_line() -> None:
    assert load_json({"a": 1}) == ({"a": 1}, None, "unnamed")
    with pytest.raises(MapError, match="constant NaN"):
        load_json('{"x": NaN}\n')
    with pytest.raises(MapError, match="invalid JSON") as info:
        load_json('{\n"x": ,\n}\n')
    assert info.value.line == 2


def test_guard_lets_only_map_error_escape() -> None:
    @guard
    def boom(kind: str) -> None:
        if kind == "map":
            raise MapError("bad map", line=3)
        if kind == "deep":
            raise RecursionError
        raise KeyError("oops")

    with pytest.raises(MapError, match="bad map") as info:
        boom("map")
    assert info.value.line == 3
    with pytest.raises(MapError, match="nested too deeply"):
        boom("deep")
    with pytest.raises(MapError, match="cannot read map \\(KeyError: 'oops'\\)"):
        boom("other")
