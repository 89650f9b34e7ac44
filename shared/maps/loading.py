"""Reading a map from a path or a bundled name: the entry points most callers want.

:func:`read_map` picks the format by suffix (``.txt`` polygon text with its sidecars, ``.geojson`` /
``.json``, ``.yaml`` / ``.yml`` ROS map_server); :func:`load_bundled` reads a map shipped in
``shared/data/maps`` with its places, danger zones and markers; :func:`load_map` takes either.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from shared.maps.geojson import read_geojson
from shared.maps.model import FloorMap, MapError
from shared.maps.polygon_text import read_polygon_txt
from shared.maps.ros import read_ros_yaml
from shared.maps.sidecars import apply_sidecars
from shared.maps.sources import guard, load_json

__all__ = ["BUNDLED", "bundled_dir", "bundled_map_path", "load_bundled", "load_map", "read_map"]

BUNDLED = ("cross", "povo2Atrium")


def bundled_map_path(name: str) -> Path:
    """Path of a map bundled inside the package (``cross``, ``povo2Atrium``)."""
    ref = resources.files("shared") / "data" / "maps" / f"{name}.txt"
    return Path(str(ref))


@guard
def read_map(path: str | Path, *, sidecars: bool = True) -> FloorMap:
    """Read any supported map file, chosen by suffix: .txt, .geojson/.json, .yaml/.yml.

    For ``.txt`` maps the sidecars next to the file (``<stem>.places.json``,
    ``<stem>_markers.json``) are applied unless ``sidecars=False``.
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix == ".txt":
        fmap = read_polygon_txt(p)
        return apply_sidecars(fmap, p) if sidecars else fmap
    if suffix in (".geojson", ".json"):
        obj, file, _ = load_json(p)
        if isinstance(obj, dict) and obj.get("cmd") == "set_qr_pos":
            raise MapError("this is a markers file, not a map (use read_markers_json)", file=file)
        if isinstance(obj, dict) and "name" not in obj:
            obj = {**obj, "name": p.stem}
        try:
            return read_geojson(obj)
        except MapError as exc:
            raise MapError(exc.reason, file=str(p), line=exc.line) from None
    if suffix in (".yaml", ".yml"):
        return read_ros_yaml(p)
    if suffix in (".pgm", ".png"):
        raise MapError("an occupancy image needs its ROS map YAML: give the .yaml file", file=str(p))
    raise MapError(f"unknown map format {suffix or '(no suffix)'!r}: use .txt, .geojson, .json, .yaml or .yml", file=str(p))


@guard
def load_bundled(name: str) -> FloorMap:
    """A map bundled in ``shared/data/maps`` with its places, danger zones and markers."""
    if name not in BUNDLED:
        raise MapError(f"unknown bundled map {name!r}; bundled: {', '.join(BUNDLED)}")
    path = bundled_map_path(name)
    return apply_sidecars(read_polygon_txt(path, name=name), path)


def bundled_dir() -> Path:
    return Path(str(resources.files("shared") / "data" / "maps"))


def load_map(name_or_path: str | Path) -> FloorMap:
    """Load a bundled map by name, or any supported file by path (:func:`read_map`)."""
    p = Path(name_or_path)
    if not p.exists() and str(name_or_path) in BUNDLED:
        return load_bundled(str(name_or_path))
    if not p.exists():
        raise MapError(
            f"no map file {str(name_or_path)!r}; give a path or one of the bundled maps: {', '.join(BUNDLED)}"
        )
    return read_map(p)
