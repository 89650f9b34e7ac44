"""The floor-map block: the map model and one module per file format.

- ``shared.maps.model``: FloorMap, MapError, Place, Marker, DangerZone, ImportReport, ring/map validation
- ``shared.maps.sources``: byte sources (path, text, bytes), size limits, JSON, the MapError-only guard
- ``shared.maps.rings``: rings as files give them (closure tolerance, repeated vertices)
- ``shared.maps.boundary``: the derived outer boundary of a map without one
- ``shared.maps.polygon_text``: polygon text (``.txt``, the reference maps)
- ``shared.maps.geojson``: GeoJSON reader and lossless writer
- ``shared.maps.ros``: ROS map_server (``.yaml`` + PGM/PNG)
- ``shared.maps.sidecars``: markers JSON, ``<stem>.places.json``, ``with_places`` and co.
- ``shared.maps.loading``: ``read_map`` (by suffix), ``load_bundled``, ``load_map``
- ``shared.maps.plot``: ``plot_map`` (matplotlib, imported on use)

This package re-exports the public API (``from shared.maps import FloorMap, load_map``). The
submodules import each other by full module path, never through this package; imports flow
model → sources → rings, boundary → formats → loading, with no cycle.
"""

from shared.maps.geojson import GEOJSON_KINDS, read_geojson, to_geojson, write_geojson
from shared.maps.loading import BUNDLED, bundled_dir, bundled_map_path, load_bundled, load_map, read_map
from shared.maps.model import (
    DangerZone,
    FloorMap,
    ImportReport,
    MapError,
    Marker,
    Place,
    Ring,
    ring_polygon,
    validate_map,
    validate_ring,
)
from shared.maps.plot import add_polygon_patches, plot_map
from shared.maps.polygon_text import read_polygon_txt
from shared.maps.ros import read_ros_bytes, read_ros_yaml, ros_image_path
from shared.maps.sidecars import read_markers_json, with_danger_zones, with_markers, with_places

__all__ = [
    "BUNDLED",
    "GEOJSON_KINDS",
    "DangerZone",
    "FloorMap",
    "ImportReport",
    "MapError",
    "Marker",
    "Place",
    "Ring",
    "add_polygon_patches",
    "bundled_dir",
    "bundled_map_path",
    "load_bundled",
    "load_map",
    "plot_map",
    "read_geojson",
    "read_map",
    "read_markers_json",
    "read_polygon_txt",
    "read_ros_bytes",
    "read_ros_yaml",
    "ros_image_path",
    "ring_polygon",
    "to_geojson",
    "validate_map",
    "validate_ring",
    "with_danger_zones",
    "with_markers",
    "with_places",
    "write_geojson",
]
