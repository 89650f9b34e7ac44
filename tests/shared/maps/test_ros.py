"""ROS map_server maps (shared/maps/ros.py): YAML fields, PGM/PNG images, rotation, rejections, garbage."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import shapely
from hypothesis import given
from hypothesis import strategies as st

from shared.maps.geojson import read_geojson, to_geojson
from shared.maps.loading import read_map
from shared.maps.model import MapError
from shared.maps.ros import read_ros_bytes, read_ros_yaml, ros_image_path
from tests.factories import FAST_HYPOTHESIS as FAST
from tests.factories import only_map_error

_DELETE = object()


RES = 0.1


def room_grid() -> np.ndarray:
    """12 x 10 m image (0.1 m cells): unknown margin, 8 x 10 m walled room, 1 x 1 m pillar."""
    img = np.full((100, 120), 205, np.uint16)  # unknown (p ≈ 0.2)
    img[10:90, 10:110] = 254  # free
    img[10:90, 10:12] = img[10:90, 108:110] = 0  # walls 0.2 m
    img[10:12, 10:110] = img[88:90, 10:110] = 0
    img[40:50, 50:60] = 0  # pillar: x 5..6, y 5..6 in image coordinates
    return img


def pgm_p5(img: np.ndarray, maxval: int = 255) -> bytes:
    h, w = img.shape
    body = img.astype(np.uint8).tobytes() if maxval < 256 else img.astype(">u2").tobytes()
    return b"P5\n# made by a test\n%d %d\n%d\n" % (w, h, maxval) + body


def pgm_p2(img: np.ndarray, maxval: int) -> bytes:
    h, w = img.shape
    rows = "\n".join(" ".join(str(int(v)) for v in r) for r in img)
    return f"P2\n{w} {h}\n# comment\n{maxval}\n{rows}\n".encode()


def ros_yaml(image: str = "room.pgm", **over: Any) -> str:
    fields: dict[str, Any] = {
        "image": image,
        "resolution": RES,
        "origin": [-1.0, -2.0, 0.0],
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.196,
    }
    fields.update(over)
    return "\n".join(f"{k}: {json.dumps(v)}" for k, v in fields.items() if v is not _DELETE) + "\n"


ROOM_FREE = 9.6 * 7.6 - 1.0  # interior of the walls minus the pillar


def write_ros(tmp_path: Path, pgm: bytes, **over: Any) -> Path:
    (tmp_path / "room.pgm").write_bytes(pgm)
    y = tmp_path / "room.yaml"
    y.write_text(ros_yaml(**over))
    return y


def test_ros_room_with_pillar(tmp_path: Path) -> None:
    m = read_ros_yaml(write_ros(tmp_path, pgm_p5(room_grid())))
    assert m.name == "room" and m.boundary_explicit
    assert m.free_area == pytest.approx(ROOM_FREE, rel=0.01)
    assert m.bounds == pytest.approx((-1.0, -2.0, 11.0, 8.0))
    # image row r (top = 0) spans y = origin_y + (100 - r - 1 .. 100 - r) * res
    assert not m.contains(-1.0 + 5.5, -2.0 + 5.5)  # pillar centre
    assert m.contains(-1.0 + 3.0, -2.0 + 5.5)  # beside the pillar
    assert not m.contains(-1.0 + 0.5, -2.0 + 0.5)  # unknown margin is an obstacle
    assert m.obstacles and all(r[0] == r[-1] for r in m.obstacles)
    assert dict(m.meta)["resolution"] == "0.1"
    back = read_geojson(to_geojson(m))
    assert back == m and back.content_hash() == m.content_hash()
    assert read_map(tmp_path / "room.yaml") == m


@pytest.mark.parametrize("variant", ["p5_16bit", "p2_8bit", "p2_16bit", "negate", "png"])
def test_ros_image_variants_agree(tmp_path: Path, variant: str) -> None:
    img = room_grid()
    over: dict[str, Any] = {}
    if variant == "p5_16bit":
        pgm = pgm_p5(img * 257, 65535)
    elif variant == "p2_8bit":
        pgm = pgm_p2(img, 255)
    elif variant == "p2_16bit":
        pgm = pgm_p2(img * 257, 65535)
    elif variant == "negate":
        pgm, over = pgm_p5(255 - img), {"negate": 1}
    else:
        import io

        from PIL import Image

        buf = io.BytesIO()
        Image.fromarray(img.astype(np.uint8)).save(buf, format="PNG")
        pgm = buf.getvalue()
    m = read_ros_yaml(write_ros(tmp_path, pgm, **over))
    assert m.free_area == pytest.approx(ROOM_FREE, rel=0.01)
    assert not m.contains(4.5, 3.5)


def test_ros_origin_yaw_rotates_the_map() -> None:
    m = read_ros_bytes(ros_yaml(origin=[0.0, 0.0, math.pi / 2]).encode(), pgm_p5(room_grid()), "rot")
    assert m.bounds == pytest.approx((-10.0, 0.0, 0.0, 12.0), abs=1e-9)
    assert m.free_area == pytest.approx(ROOM_FREE, rel=0.01)
    assert not m.contains(-5.5, 5.5)  # the pillar, rotated by 90°


def test_ros_room_without_walls_has_no_holes_problem() -> None:
    """A walled room inside unknown space: the obstacle has a hole; rings stay hole-free."""
    m = read_ros_bytes(ros_yaml().encode(), pgm_p5(room_grid()), "r")
    for ring in m.obstacles:
        assert shapely.Polygon(ring).is_valid
    assert m.name == "r"


@pytest.mark.parametrize(
    ("over", "reason"),
    [
        ({"resolution": _DELETE}, "missing field 'resolution'"),
        ({"resolution": 0}, "'resolution' must be > 0"),
        ({"resolution": "fine"}, "'resolution' must be a finite number"),
        ({"origin": [0, 0, "x"]}, "'origin' must be \\[x, y, yaw\\]"),
        ({"origin": 5}, "'origin' must be"),
        ({"negate": 2}, "'negate' must be 0 or 1"),
        ({"occupied_thresh": 0.1}, "free_thresh.*<= occupied_thresh"),
        ({"free_thresh": -1}, "free_thresh"),
        ({"mode": "raw"}, "mode 'raw' is not supported"),
        ({"image": _DELETE}, "missing field 'image'"),
        ({"resolution": 100.0}, "max_extent_m"),
    ],
)
def test_ros_yaml_field_rejections(tmp_path: Path, over: dict[str, Any], reason: str) -> None:
    y = write_ros(tmp_path, pgm_p5(room_grid()), **over)
    with pytest.raises(MapError, match=reason) as info:
        read_ros_yaml(y)
    assert info.value.file is not None


@pytest.mark.parametrize(
    ("pgm", "reason"),
    [
        (b"", "image is empty"),
        (b"GIF89a....", "not a PGM image"),
        (b"P6\n2 2\n255\n" + bytes(12), "only grey PGM"),
        (b"P5\n2 2\n", "header truncated"),
        (b"P5\n2 x\n255\n", "bad token"),
        (b"P5\n0 2\n255\n", "must be positive"),
        (b"P5\n2 2\n70000\n" + bytes(8), "maxval 70000"),
        (b"P5\n99999 99999\n255\n", "more than"),
        (b"P5\n4 4\n255\n" + bytes(10), "pixels truncated: 10 bytes, expected 16"),
        (b"P5\n2 2\n255", "one whitespace byte"),
        (b"P2\n2 2\n255\n1 2 3\n", "pixels truncated: 3 values"),
        (b"P2\n2 2\n255\n1 2 3 x\n", "non-negative integers"),
        (b"P2\n2 2\n9\n1 2 3 10\n", "exceeds maxval 9"),
        (b"P5\n2 2\n255\n" + bytes(4), "no free cells"),
        (b"\x89PNG\r\n\x1a\n garbage", "cannot decode image"),
    ],
)
def test_ros_image_rejections(pgm: bytes, reason: str) -> None:
    with pytest.raises(MapError, match=reason):
        read_ros_bytes(ros_yaml().encode(), pgm, "bad")


def test_ros_missing_image_and_bad_yaml(tmp_path: Path) -> None:
    y = tmp_path / "m.yaml"
    y.write_text(ros_yaml(image="nothere.pgm"))
    with pytest.raises(MapError, match="'nothere.pgm' named by the YAML does not exist") as info:
        read_ros_yaml(y)
    assert info.value.file == str(y)
    with pytest.raises(MapError, match="'nothere.pgm' named by the YAML does not exist"):
        ros_image_path(y)
    (tmp_path / "nothere.pgm").write_bytes(b"P5 1 1 255\n\x00")
    assert ros_image_path(y) == tmp_path / "nothere.pgm"  # relative to the YAML
    y.write_text("image: [unclosed\nresolution: 0.1\n")
    with pytest.raises(MapError, match="invalid YAML"):
        read_ros_yaml(y)
    y.write_text("- just\n- a list\n")
    with pytest.raises(MapError, match="must be a mapping"):
        read_ros_yaml(y)
    with pytest.raises(MapError, match="as bytes"):
        read_ros_bytes("text", b"", "x")  # type: ignore[arg-type]


@FAST
@given(st.binary(max_size=300), st.binary(max_size=300))
def test_random_bytes_ros(yaml_bytes: bytes, pgm: bytes) -> None:
    only_map_error(read_ros_bytes, yaml_bytes, pgm, "g")


@FAST
@given(
    st.sampled_from([b"P5", b"P2", b"P5 ", b"P2\n3 3\n255\n", b"P5\n3 3\n65535\n", b"P5\n3 3\n255\n"]),
    st.binary(max_size=80),
)
def test_random_pgm_bodies(head: bytes, body: bytes) -> None:
    only_map_error(read_ros_bytes, ros_yaml().encode(), head + body, "g")


def test_ros_import_report_counts_generated_rings() -> None:
    m = read_ros_bytes(ros_yaml().encode(), pgm_p5(room_grid()), "r")
    rep = m.import_report
    assert rep is not None and rep.source_format == "ros-map" and rep.tolerance_m is None
    assert rep.rings == len(m.obstacles) + rep.rings_dropped and not rep.repaired
    assert "rings read (ros-map)" in rep.summary() and "closed within" not in rep.summary()
