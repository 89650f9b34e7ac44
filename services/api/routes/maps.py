"""``/maps``: upload (polygon text, GeoJSON, ROS yaml + pgm), list, get (metadata, GeoJSON,
PNG), edit places / danger zones (PATCH or re-upload with PUT), delete."""

from __future__ import annotations

import dataclasses
import json
from pathlib import PurePath
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Depends, File, Form, UploadFile
from fastapi.responses import FileResponse

from services.api.context import ApiContext, ApiError
from services.api.deps import get_ctx, require_token
from services.api.schemas import Ident, MapInfo, MapPatch, Problem
from services.api.store import slug
from shared.maps.model import DangerZone, FloorMap, MapError

router = APIRouter(prefix="/maps", tags=["maps"])
ERRORS: dict[int | str, dict[str, Any]] = {
    401: {"model": Problem}, 404: {"model": Problem}, 409: {"model": Problem}, 413: {"model": Problem},
    422: {"model": Problem},
}  # fmt: skip

Format = Literal["auto", "polygon", "geojson", "ros"]


def _format_of(filename: str, data: bytes, image: bool, fmt: Format) -> str:
    if fmt != "auto":
        return fmt
    suffix = PurePath(filename or "").suffix.lower()
    if image or suffix in (".yaml", ".yml"):
        return "ros"
    if suffix in (".geojson", ".json"):
        return "geojson"
    if suffix == ".txt":
        return "polygon"
    return "geojson" if data.lstrip()[:1] == b"{" else "polygon"


def parse_upload(filename: str, data: bytes, image: bytes | None, fmt: Format, name: str | None) -> tuple[FloorMap, str]:
    """Validated FloorMap from uploaded bytes (MapError → 422 with file/line/reason)."""
    from shared import maps as map_io

    kind = _format_of(filename, data, image is not None, fmt)
    stem = PurePath(filename or "upload").stem or "upload"
    map_name = name or stem
    if kind == "ros":
        if image is None:
            raise ApiError(422, "a ROS map needs its occupancy image: send the .pgm as the 'image' form field", "bad_map")
        fmap = map_io.read_ros_bytes(data, image, map_name)
    elif kind == "geojson":
        fmap = map_io.read_geojson(data)
    else:
        fmap = map_io.read_polygon_txt(data, map_name)
    if name or not fmap.name or fmap.name in ("upload", "<bytes>"):
        fmap = dataclasses.replace(fmap, name=map_name)
    return fmap, kind


async def _read(f: UploadFile | None) -> bytes | None:
    return None if f is None else await f.read()


def _map_error(exc: MapError, filename: str) -> ApiError:
    where = ""
    if exc.line is not None:
        where = f"{filename or 'upload'}:{exc.line}: "
    return ApiError(422, f"invalid map: {where}{exc.reason}", "bad_map")


async def _upload(
    ctx: ApiContext, map_id: str | None, file: UploadFile, image: UploadFile | None, fmt: Format,
    name: str | None, replace: bool,
) -> dict[str, Any]:  # fmt: skip
    data = await _read(file) or b""
    img = await _read(image)
    if not data.strip():
        raise ApiError(422, "the uploaded map file is empty", "bad_map")
    try:
        fmap, kind = parse_upload(file.filename or "", data, img, fmt, name)
    except MapError as exc:
        raise _map_error(exc, file.filename or "") from None
    mid = map_id or slug(name or fmap.name)
    ctx.store.put_map(mid, fmap, source_format=kind, replace=replace)
    ctx.store.set_import_report(mid, fmap.import_report.as_dict() if fmap.import_report is not None else None)
    return ctx.map_info(mid)


@router.post("", status_code=201, response_model=MapInfo, responses=ERRORS, dependencies=[Depends(require_token)])
async def upload_map(
    file: Annotated[UploadFile, File(description="the map: polygon .txt, .geojson, or ROS .yaml")],
    image: Annotated[UploadFile | None, File(description="ROS occupancy image (.pgm) when file is a ROS .yaml")] = None,
    format: Annotated[Format, Form(description="auto = by file suffix / content")] = "auto",
    name: Annotated[str | None, Form(min_length=1, max_length=128, description="map name (default: from the file)")] = None,
    map_id: Annotated[Ident | None, Form(description="id to store it under (default: from the name)")] = None,
    ctx: ApiContext = Depends(get_ctx),
) -> dict[str, Any]:
    """Upload a new map; it is validated by the importers (bad maps: 422 saying file, line and reason)."""
    return await _upload(ctx, map_id, file, image, format, name, replace=False)


@router.get("", response_model=list[MapInfo])
def list_maps(ctx: ApiContext = Depends(get_ctx)) -> list[dict[str, Any]]:
    return [ctx.map_info(m.id) for m in ctx.store.list_maps()]


@router.get("/{map_id}", response_model=MapInfo, responses=ERRORS)
def get_map(map_id: Ident, ctx: ApiContext = Depends(get_ctx)) -> dict[str, Any]:
    return ctx.map_info(map_id)


@router.put("/{map_id}", response_model=MapInfo, responses=ERRORS, dependencies=[Depends(require_token)])
async def replace_map(
    map_id: Ident,
    file: Annotated[UploadFile, File(description="the map: polygon .txt, .geojson, or ROS .yaml")],
    image: Annotated[UploadFile | None, File(description="ROS occupancy image (.pgm)")] = None,
    format: Annotated[Format, Form()] = "auto",
    name: Annotated[str | None, Form(min_length=1, max_length=128)] = None,
    ctx: ApiContext = Depends(get_ctx),
) -> dict[str, Any]:
    """Re-upload a map (new version; behavioural maps stay usable while the walls are unchanged)."""
    return await _upload(ctx, map_id, file, image, format, name, replace=True)


@router.patch("/{map_id}", response_model=MapInfo, responses=ERRORS, dependencies=[Depends(require_token)])
def patch_map(map_id: Ident, body: MapPatch, ctx: ApiContext = Depends(get_ctx)) -> dict[str, Any]:
    """Replace the named places and/or danger zones (validated: places must be in free space)."""
    from shared import maps as map_io

    rec = ctx.store.get_map(map_id)
    fmap = ctx.store.load_map(map_id)
    try:
        if body.name is not None:
            fmap = dataclasses.replace(fmap, name=body.name)
        if body.places is not None:
            fmap = map_io.with_places(fmap, [p.model_dump() for p in body.places], replace=True)
        if body.danger_zones is not None:
            zones = [DangerZone(z.name, tuple((float(x), float(y)) for x, y in z.ring)) for z in body.danger_zones]
            fmap = map_io.with_danger_zones(fmap, zones, replace=True)
        fmap.validate()
    except MapError as exc:
        raise ApiError(422, f"invalid edit of map {map_id!r}: {exc.reason}", "bad_map") from None
    ctx.store.put_map(map_id, fmap, source_format=rec.source_format, replace=True)
    return ctx.map_info(map_id)


@router.delete("/{map_id}", status_code=200, responses=ERRORS, dependencies=[Depends(require_token)])
def delete_map(map_id: Ident, ctx: ApiContext = Depends(get_ctx)) -> dict[str, str]:
    """Delete a map and its behavioural maps (409 while a robot's current mission uses it)."""
    ctx.store.delete_map(map_id)
    ctx.store.set_import_report(map_id, None)  # a later map under this id gets its own report
    return {"deleted": map_id}


@router.get("/{map_id}/geojson", responses={404: {"model": Problem}, 200: {"content": {"application/geo+json": {}}}})
def get_geojson(map_id: Ident, ctx: ApiContext = Depends(get_ctx)) -> Any:
    from fastapi.responses import Response

    rec = ctx.store.get_map(map_id)
    data = ctx.store.map_path(rec).read_bytes()
    json.loads(data)  # stored files are always complete; fail loudly if not
    return Response(data, media_type="application/geo+json")


@router.get("/{map_id}/png", responses={404: {"model": Problem}, 200: {"content": {"image/png": {}}}},
            response_class=FileResponse)  # fmt: skip
def get_png(map_id: Ident, ctx: ApiContext = Depends(get_ctx)) -> FileResponse:
    return FileResponse(ctx.map_png(map_id), media_type="image/png")
