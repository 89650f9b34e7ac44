"""Where map bytes come from, and the guard every importer wears.

Every importer returns a validated, immutable :class:`shared.maps.model.FloorMap` or raises
:class:`shared.maps.model.MapError` (``file``, ``line`` where it applies, and a ``reason``). No other
exception escapes an importer, whatever bytes it is given (:func:`guard`), and a map is never half parsed.

A source is a :class:`~pathlib.Path`, a ``str`` that names a file (no newline, ends in a suffix or
exists), other text (the content itself) or ``bytes`` (UTF-8, a BOM is accepted). Size limits:
text, JSON and YAML maps at most :data:`MAX_TEXT_BYTES`, a ROS YAML at most :data:`MAX_YAML_BYTES`,
an occupancy image at most :data:`MAX_PIXELS` pixels. NUL bytes and non-UTF-8 text are refused
with the line they are on. JSON constants ``NaN``/``Infinity`` are refused (coordinates must be finite).
"""

from __future__ import annotations

import functools
import json
import math
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn, ParamSpec, TypeVar

from shared.maps.model import MapError

__all__ = [
    "MAX_PIXELS",
    "MAX_TEXT_BYTES",
    "MAX_YAML_BYTES",
    "decode_text",
    "guard",
    "is_num",
    "load_json",
    "looks_like_path",
    "maps_settings",
    "position",
    "read_bytes",
    "text_source",
]

MAX_TEXT_BYTES = 64 * 1024 * 1024  # a text/JSON/YAML map larger than this is refused
MAX_YAML_BYTES = 1024 * 1024
MAX_PIXELS = 50_000_000  # ~7000 x 7000 cells

P = ParamSpec("P")
T = TypeVar("T")


def maps_settings() -> Any:
    from shared.settings import get_settings

    return get_settings().maps


def guard(func: Callable[P, T]) -> Callable[P, T]:
    """Last-resort net: an importer lets only MapError escape (bugs still show their type)."""

    @functools.wraps(func)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> T:
        try:
            return func(*args, **kwargs)
        except MapError:
            raise
        except RecursionError:
            raise MapError("input is nested too deeply to read") from None
        except MemoryError:
            raise MapError("input is too large to load") from None
        except Exception as exc:  # noqa: BLE001 - the contract is MapError only
            raise MapError(f"cannot read map ({type(exc).__name__}: {exc})") from exc

    return wrapper


# ---------------------------------------------------------------------- sources
def looks_like_path(s: str) -> bool:
    if "\n" in s or len(s) >= 4096 or not s.strip():
        return False
    return Path(s).is_file() or re.search(r"\.[A-Za-z][A-Za-z0-9]{0,7}$", s) is not None


def read_bytes(path: Path, limit: int = MAX_TEXT_BYTES) -> bytes:
    try:
        if not path.is_file():
            raise MapError("no such file", file=str(path))
        size = path.stat().st_size
        if size > limit:
            raise MapError(f"file is {size} bytes, more than the {limit} byte limit", file=str(path))
        return path.read_bytes()
    except OSError as exc:
        raise MapError(f"cannot read file ({exc.strerror or exc})", file=str(path)) from None


def decode_text(data: bytes, file: str | None) -> str:
    if len(data) > MAX_TEXT_BYTES:
        raise MapError(f"input is {len(data)} bytes, more than the {MAX_TEXT_BYTES} byte limit", file=file)
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise MapError(f"not UTF-8 text (bad byte 0x{data[exc.start]:02x})", file=file, line=line) from None
    if "\x00" in text:
        line = text[: text.index("\x00")].count("\n") + 1
        raise MapError("binary data (NUL byte) in a text map", file=file, line=line)
    return text


def text_source(src: str | Path | bytes | bytearray) -> tuple[str, str | None, str]:
    """(text, file label or None, default name)."""
    if isinstance(src, (bytes, bytearray)):
        return decode_text(bytes(src), None), None, "unnamed"
    if isinstance(src, Path) or (isinstance(src, str) and looks_like_path(src)):
        p = Path(src)
        return decode_text(read_bytes(p), str(p)), str(p), p.stem.split(".")[0] or "unnamed"
    if isinstance(src, str):
        if "\x00" in src:
            raise MapError("binary data (NUL byte) in a text map")
        return src, None, "unnamed"
    raise MapError(f"expected a path, text or bytes, got {type(src).__name__}")


def is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def position(v: Any, where: str, file: str | None) -> tuple[float, float]:
    if not isinstance(v, list) or len(v) not in (2, 3) or not all(is_num(c) for c in v):
        raise MapError(f"{where}: a position must be [x, y] numbers, got {json.dumps(v)[:60]}", file=file)
    x, y = float(v[0]), float(v[1])
    if not (math.isfinite(x) and math.isfinite(y)):
        raise MapError(f"{where}: coordinates must be finite", file=file)
    return x, y


def load_json(src: Any) -> tuple[Any, str | None, str]:
    if isinstance(src, (dict, list)):
        return src, None, "unnamed"
    text, file, default = text_source(src)

    def bad_constant(c: str) -> NoReturn:
        raise MapError(f"JSON constant {c} is not allowed (coordinates must be finite)", file=file)

    try:
        return json.loads(text, parse_constant=bad_constant), file, default
    except json.JSONDecodeError as exc:
        raise MapError(f"invalid JSON: {exc.msg} (column {exc.colno})", file=file, line=exc.lineno) from None
