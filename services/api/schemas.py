"""Request and response models of the HTTP API (pydantic v2; they generate the OpenAPI schema)."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, model_validator

# strict: a JSON number, as the schema says (lax mode would take true or "1.5")
Coord = Annotated[float, Field(ge=-1e5, le=1e5, allow_inf_nan=False, strict=True)]


def _json_integer(v: Any) -> Any:
    """A JSON Schema ``integer``: 3 or 3.0, never true/false or "3" (which lax pydantic would take)."""
    if isinstance(v, bool | str | bytes):
        raise ValueError("must be an integer")
    return v

Ident = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_\-]+$")]
PlaceName = Annotated[str, Field(min_length=1, max_length=64)]


class _In(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Problem(BaseModel):
    """Every 4xx/5xx body: ``detail`` says what is wrong; ``kind`` classifies it where useful."""

    detail: Any
    kind: str | None = None


# ---------------------------------------------------------------------- maps
class PlaceIO(_In):
    name: PlaceName
    x: Coord
    y: Coord


class DangerZoneIO(_In):
    name: PlaceName
    ring: list[Annotated[list[Coord], Field(min_length=2, max_length=2)]] = Field(
        min_length=4, max_length=10000, description="closed ring [[x, y], ...]: the last vertex repeats the first"
    )


class MapPatch(_In):
    """Edit a map's named places and danger zones (each list, when given, replaces the old one)."""

    name: Annotated[str, Field(min_length=1, max_length=128)] | None = None
    places: list[PlaceIO] | None = Field(None, max_length=1000)
    danger_zones: list[DangerZoneIO] | None = Field(None, max_length=1000)


class ImportReportIO(BaseModel):
    """What the importer repaired when the map was uploaded (shared.maps.model.ImportReport)."""

    source_format: str = Field(description="polygon-text, geojson or ros-map")
    rings: int = Field(description="rings read (obstacles, wall, danger zones)")
    rings_closed: int = Field(description="rings whose ends were within tolerance_m, closed exactly")
    max_closure_gap_m: float
    duplicate_vertices: int = Field(description="consecutive vertices within tolerance_m merged")
    rings_dropped: int = Field(description="generated rings dropped (ROS slivers)")
    tolerance_m: float | None = Field(description="settings.maps.ring_closure_tolerance_m; null for generated rings")
    notes: list[str] = Field(description="where, for the first repairs")


class MapInfo(BaseModel):
    id: str
    name: str
    content_hash: str
    source_format: str
    bundled: bool
    version: int
    bounds: list[float] = Field(description="[minx, miny, maxx, maxy] in metres")
    free_area_m2: float
    obstacles: int
    places: list[PlaceIO]
    danger_zones: list[DangerZoneIO]
    markers: int
    active_bmap_id: str | None
    in_use_by: list[str] = Field(description="robots whose current mission uses this map")
    created_s: float
    updated_s: float
    import_report: ImportReportIO | None = Field(None, description="what the importer repaired (null: not recorded)")


# ---------------------------------------------------------------------- behavioural maps
class BuildRequest(_In):
    seed: Annotated[int, Field(ge=0, le=2**31 - 1), BeforeValidator(_json_integer)] = 0
    # (the bounds before the validator: after it they would not reach the JSON Schema)
    workers: Annotated[int, Field(ge=1, le=64), BeforeValidator(_json_integer)] | None = Field(
        None, description="build processes (None = builder default)")
    model: Ident | None = Field(None, description="classifier model name under models/ (None = settings.classifier.model)")


class JobInfo(BaseModel):
    id: str
    map_id: str
    state: Literal["queued", "running", "done", "failed", "cancelled"]
    fraction: float
    stage: str
    artefact_id: str | None
    error: str | None
    params: dict[str, Any]
    created_s: float
    updated_s: float


class BmapInfo(BaseModel):
    id: str
    map_id: str
    active: bool
    map_hash: str
    matches_map: bool = Field(description="built for the map's current content")
    model_id: str
    summary: dict[str, Any]
    job_id: str | None
    created_s: float


class BmapList(BaseModel):
    active_bmap_id: str | None
    behavioural_maps: list[BmapInfo]
    jobs: list[JobInfo]


# ---------------------------------------------------------------------- robots
def _destination_schema(schema: dict[str, Any], cls: type) -> None:
    """The OpenAPI form of a destination: exactly one of two objects, a point or a place (what the
    validator accepts, no more, no less)."""
    props = schema.pop("properties")
    for k in ("required", "type", "additionalProperties"):
        schema.pop(k, None)

    def non_null(p: dict[str, Any]) -> dict[str, Any]:
        alts = [a for a in p.get("anyOf", [p]) if a.get("type") != "null"]
        out = dict(alts[0])
        for k in ("description", "title"):
            if k in p:
                out[k] = p[k]
        return out

    map_id = props["map_id"]
    schema["oneOf"] = [
        {"type": "object", "title": "point", "description": "a point of the map (metres)",
         "properties": {"x": non_null(props["x"]), "y": non_null(props["y"]), "map_id": map_id},
         "required": ["x", "y"], "additionalProperties": False},
        {"type": "object", "title": "place", "description": "a named place of the map",
         "properties": {"place": non_null(props["place"]), "map_id": map_id},
         "required": ["place"], "additionalProperties": False},
    ]  # fmt: skip


class DestinationIn(_In):
    """A destination: either a point (``x`` and ``y`` in metres) or a named ``place`` of the map, not both."""

    model_config = ConfigDict(extra="forbid", json_schema_extra=_destination_schema)

    x: Coord | None = None
    y: Coord | None = None
    place: PlaceName | None = None
    map_id: Ident | None = Field(None, description="map to plan on (default: the robot's mission map, else settings)")

    @model_validator(mode="before")
    @classmethod
    def _one_goal(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        keys = set(data)
        if "place" in keys:
            if keys & {"x", "y"}:
                raise ValueError("give either x and y, or place, not both")
            if data["place"] is None:
                raise ValueError("place must be a place name (or give x and y instead)")
        elif not {"x", "y"} <= keys:
            raise ValueError("a destination needs both x and y (metres), or a place name")
        else:
            for k in ("x", "y"):
                if data[k] is None:
                    raise ValueError(f"{k} must be a number of metres")
        return data


class PoseIn(_In):
    """Where the walker stands: ``x``, ``y`` (metres) and heading ``theta`` (radians, 0 = +x, CCW)."""

    x: Coord
    y: Coord
    theta: Annotated[float, Field(ge=-100.0, le=100.0, allow_inf_nan=False, strict=True, description="heading (rad)")]
    map_id: Ident | None = Field(None, description="the map the pose is on (default: the robot's map, as for a destination)")


class PoseOut(BaseModel):
    robot_id: str
    map_id: str
    x: float
    y: float
    theta: float
    taken: bool = Field(description="the localiser published a pose from it within settings.api.pose_confirm_s")
    pose: dict[str, float] | None = Field(description="the localiser's latest pose (x, y, theta, age_s), if any")
    detail: str


class SnapshotIn(_In):
    reason: Annotated[str, Field(min_length=1, max_length=40, pattern=r"^[A-Za-z0-9_\-]+$")] = "api"
    note: Annotated[str, Field(max_length=500)] = ""


class SnapshotOut(BaseModel):
    robot_id: str
    path: str = Field(description="the snapshot file (written in the background; complete once it exists)")
    messages: int
    start_s: float
    end_s: float


class XY(BaseModel):
    x: float
    y: float


class MissionOut(BaseModel):
    mission_id: str
    robot_id: str
    map_id: str
    bmap_id: str
    state: str
    goal: XY
    place: str | None
    start: XY | None = None
    route: dict[str, Any] = Field(description="GeoJSON Feature: the route as a LineString, its cell references in properties")
    created_s: float


class CancelOut(BaseModel):
    mission_id: str
    robot_id: str
    state: str


class RobotInfo(BaseModel):
    robot_id: str
    configured: bool
    seen: bool
    services: list[str]


class RobotStatus(BaseModel):
    robot_id: str
    configured: bool
    seen: bool
    pose: dict[str, float] | None = Field(description="x, y, theta (rad), v, age_s")
    cell: dict[str, int] | None
    ref_class: str | None
    confidence: dict[str, float] | None = Field(description="left, right, straight, age_s")
    epsilon: float | None
    lambda_: float | None = Field(alias="lambda", serialization_alias="lambda")
    torques: dict[str, float] | None = Field(description="commanded (controller) and applied (motor) torques, N·m")
    mode: str | None
    reason: str | None
    in_danger_zone: bool | None
    deviation_m: float | None
    motor_state: str | None
    mission: dict[str, Any] | None
    services: dict[str, bool]
    map_id: str = Field(description="the map destinations are planned on by default")

    model_config = ConfigDict(populate_by_name=True)


class Health(BaseModel):
    status: Literal["ok", "degraded"]
    store: str
    bus: bool
    maps: int
    jobs_running: int
    version: str
