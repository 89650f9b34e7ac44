"""/maps: upload in every format, validation errors, list/get/GeoJSON/PNG, PATCH, PUT, delete."""

from __future__ import annotations

import json

from shared import maps as map_io
from shared.maps.loading import load_map
from tests.api.conftest import AUTH


def block(x0, y0, x1, y1):
    return f"5\n{x0} {y0}\n{x1} {y0}\n{x1} {y1}\n{x0} {y1}\n{x0} {y0}\n"


# two corner blocks span a 10 x 10 m box (the derived boundary), one block in the middle
SQUARE_TXT = ("# test room\n" + block(0, 0, 1, 1) + block(9, 9, 10, 10) + block(4, 4, 6, 6)).encode()

BOWTIE_TXT = b"5\n0 0\n4 4\n4 0\n0 4\n0 0\n"


def up(client, files, data=None, headers=AUTH):
    return client.post("/maps", files=files, data=data or {}, headers=headers)


def test_bundled_maps_are_registered(client):
    r = client.get("/maps")
    assert r.status_code == 200
    ids = {m["id"] for m in r.json()}
    assert {"cross", "povo2Atrium"} <= ids
    cross = client.get("/maps/cross").json()
    assert cross["bundled"] and {p["name"] for p in cross["places"]} >= {"centre", "west", "east"}
    assert cross["content_hash"] == load_map("cross").content_hash()


def test_upload_polygon_txt_get_geojson_png_and_delete(client):
    r = up(client, {"file": ("room.txt", SQUARE_TXT, "text/plain")})
    assert r.status_code == 201, r.text
    info = r.json()
    assert info["id"] == "room" and info["source_format"] == "polygon" and info["version"] == 1
    assert info["free_area_m2"] > 0
    g = client.get("/maps/room/geojson")
    assert g.status_code == 200 and g.headers["content-type"].startswith("application/geo+json")
    back = map_io.read_geojson(g.content)
    assert back.content_hash() == info["content_hash"]
    png = client.get("/maps/room/png")
    assert png.status_code == 200 and png.content[:8] == b"\x89PNG\r\n\x1a\n"
    assert client.delete("/maps/room", headers=AUTH).status_code == 200
    assert client.get("/maps/room").status_code == 404


def test_upload_geojson_round_trip(client):
    gj = map_io.to_geojson(load_map("cross"))
    r = up(client, {"file": ("cross2.geojson", json.dumps(gj).encode(), "application/geo+json")}, {"map_id": "cross2"})
    assert r.status_code == 201, r.text
    assert r.json()["content_hash"] == load_map("cross").content_hash()
    # same id again without PUT → 409 with a reason
    r = up(client, {"file": ("cross2.geojson", json.dumps(gj).encode(), "application/json")}, {"map_id": "cross2"})
    assert r.status_code == 409 and "PUT /maps/cross2" in r.json()["detail"]


def test_upload_ros_yaml_and_pgm(client):
    w, h = 40, 30
    pix = bytearray([254] * (w * h))
    for y in range(10, 20):
        for x in range(15, 25):
            pix[y * w + x] = 0
    pgm = f"P5\n{w} {h}\n255\n".encode() + bytes(pix)
    yaml = b"image: room.pgm\nresolution: 0.1\norigin: [0.0, 0.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"
    r = up(client, {"file": ("ros.yaml", yaml, "text/yaml"), "image": ("room.pgm", pgm, "image/x-portable-graymap")})
    assert r.status_code == 201, r.text
    assert r.json()["source_format"] == "ros" and r.json()["obstacles"] >= 1
    # a YAML without its image is refused with a reason
    r = up(client, {"file": ("ros2.yaml", yaml, "text/yaml")})
    assert r.status_code == 422 and "image" in r.json()["detail"]


def test_bad_maps_get_422_with_reason(client):
    r = up(client, {"file": ("bow.txt", BOWTIE_TXT, "text/plain")})
    assert r.status_code == 422
    assert "self-intersecting" in r.json()["detail"]
    r = up(client, {"file": ("bad.txt", b"5\n0 0\n1 x\n", "text/plain")})
    assert r.status_code == 422 and "bad.txt:3" in r.json()["detail"] and "'x'" in r.json()["detail"]
    r = up(client, {"file": ("bad.geojson", b"{\"type\": \"FeatureCollection\", \"features\": 3}", "application/json")})
    assert r.status_code == 422 and r.json()["kind"] == "bad_map"
    r = up(client, {"file": ("empty.txt", b"   ", "text/plain")})
    assert r.status_code == 422 and "empty" in r.json()["detail"]
    r = up(client, {"file": ("junk.bin", bytes(range(256)) * 4, "application/octet-stream")})
    assert r.status_code == 422
    r = up(client, {"file": ("x.txt", SQUARE_TXT, "text/plain")}, {"map_id": "no spaces/allowed"})
    assert r.status_code == 422
    assert all(m["id"] != "bow" for m in client.get("/maps").json())


def test_patch_places_and_danger_zones(client):
    body = {
        "places": [{"name": "door", "x": 1.0, "y": 10.0}, {"name": "hub", "x": 10.0, "y": 10.0}],
        "danger_zones": [{"name": "stairs", "ring": [[9, 9], [11, 9], [11, 11], [9, 11], [9, 9]]}],
    }
    r = client.patch("/maps/cross", json=body, headers=AUTH)
    assert r.status_code == 200, r.text
    info = r.json()
    assert [p["name"] for p in info["places"]] == ["door", "hub"]
    assert info["danger_zones"][0]["name"] == "stairs" and info["version"] == 2
    gj = client.get("/maps/cross/geojson").json()
    assert {f["properties"].get("name") for f in gj["features"] if f["properties"]["kind"] == "danger"} == {"stairs"}
    # a place inside an obstacle is refused and nothing changes
    r = client.patch("/maps/cross", json={"places": [{"name": "wall", "x": 2.0, "y": 2.0}]}, headers=AUTH)
    assert r.status_code == 422 and "free space" in r.json()["detail"]
    assert client.get("/maps/cross").json()["version"] == 2
    # unknown fields / bad rings are pydantic 422s that say what is wrong
    r = client.patch("/maps/cross", json={"placez": []}, headers=AUTH)
    assert r.status_code == 422 and "placez" in json.dumps(r.json())
    r = client.patch("/maps/cross", json={"danger_zones": [{"name": "x", "ring": [[0, 0], [1, 1]]}]}, headers=AUTH)
    assert r.status_code == 422


def test_put_replaces_map_with_new_version(client):
    r = up(client, {"file": ("room.txt", SQUARE_TXT, "text/plain")})
    assert r.status_code == 201
    bigger = (block(0, 0, 1, 1) + block(11, 9, 12, 10) + block(4, 4, 6, 6)).encode()
    r = client.put("/maps/room", files={"file": ("room.txt", bigger, "text/plain")}, headers=AUTH)
    assert r.status_code == 200, r.text
    assert r.json()["version"] == 2 and r.json()["bounds"][2] == 12.0


def test_unknown_map_404(client):
    for path in ("/maps/nope", "/maps/nope/geojson", "/maps/nope/png"):
        r = client.get(path)
        assert r.status_code == 404 and "nope" in r.json()["detail"]
    assert client.delete("/maps/nope", headers=AUTH).status_code == 404


def test_import_report_in_map_metadata(client):
    assert SQUARE_TXT.endswith(b"4 6\n4 4\n")
    cad = SQUARE_TXT[:-4] + b"4 4.000001\n"  # the middle block's ring 1 µm short of closing
    r = up(client, {"file": ("cad.txt", cad, "text/plain")})
    assert r.status_code == 201, r.text
    rep = r.json()["import_report"]
    assert rep["source_format"] == "polygon-text" and rep["rings"] == 3 and rep["rings_closed"] == 1
    assert rep["tolerance_m"] == 0.001 and rep["max_closure_gap_m"] > 0 and rep["notes"] == ["line 14: closed (gap 1e-06 m)"]
    assert client.get("/maps/cad").json()["import_report"] == rep  # kept with the map, not recomputed
    exact = up(client, {"file": ("room.txt", SQUARE_TXT, "text/plain")}).json()
    assert exact["content_hash"] == r.json()["content_hash"] and exact["import_report"]["rings_closed"] == 0
    bundled = client.get("/maps/cross").json()["import_report"]
    assert bundled["rings"] == 4 and bundled["rings_closed"] == 0
    # a ring open by 5 cm is refused, and the reason names the gap
    bad = up(client, {"file": ("open.txt", SQUARE_TXT[:-4] + b"4 4.05\n", "text/plain")})
    assert bad.status_code == 422 and "is 0.05 m from its first (4.0, 4.0)" in bad.json()["detail"]
    # PATCH keeps the report (the walls are the same), DELETE forgets it
    assert client.patch("/maps/cad", json={"name": "cad2"}, headers=AUTH).json()["import_report"] == rep
    assert client.delete("/maps/cad", headers=AUTH).status_code == 200
    again = up(client, {"file": ("cad.txt", SQUARE_TXT, "text/plain")}).json()
    assert again["import_report"]["rings_closed"] == 0
