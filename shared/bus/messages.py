"""Every bus message, as frozen pydantic v2 models, and the msgpack codec.

Units are in the field names: ``_m`` metres, ``_rad`` radians, ``_s`` seconds,
``_mps`` m/s, ``_rps`` rad/s, ``_nm`` N·m, ``_1pm`` 1/m. Angles: 0 = +x, CCW positive.
``stamp_s`` is wall-clock time (``time.time()``) at publication.

Every model carries ``schema`` (its schema version, :attr:`Message.SCHEMA`), ``robot_id``
and ``stamp_s``. ``encode(model)`` gives a msgpack map of the fields;
``decode(payload, Model)`` raises :class:`DecodeError` — and nothing else — for malformed
msgpack, wrong types, missing or unknown fields, NaN/inf where a finite number is
required, an unknown schema version, or a payload over the size cap.
"""

from __future__ import annotations

import math
import time
from typing import Annotated, Any, ClassVar, Literal, TypeVar

import msgpack
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from shared.settings import BusSettings, ControllerSettings

# the numbers live in shared/settings.py (one home): the payload cap of decode (settings.bus.max_payload_bytes;
# some models allow a multiple of it) and the goal tolerance of a Mission (settings.controller.goal_tolerance_m;
# the mission builders of shared.guidance.missions set it from the settings)
DEFAULT_MAX_BYTES: int = BusSettings.model_fields["max_payload_bytes"].default
DEFAULT_GOAL_TOLERANCE_M: float = ControllerSettings.model_fields["goal_tolerance_m"].default

Finite = Annotated[float, Field(allow_inf_nan=False)]
Prob = Annotated[float, Field(ge=0.0, le=1.0, allow_inf_nan=False)]
NonNeg = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
Torque = Annotated[float, Field(ge=-1000.0, le=1000.0, allow_inf_nan=False)]
Seq = Annotated[int, Field(ge=0, lt=2**63)]
Name = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_\-]+$")]
ClassName = Literal["left", "right", "straight"]
GuidanceMode = Literal["guiding", "disengaged", "idle", "degraded", "blocked"]


class DecodeError(ValueError):
    """A payload could not be decoded into the expected message model."""

    def __init__(self, model: str, reason: str) -> None:
        self.model = model
        self.reason = reason
        super().__init__(f"cannot decode {model}: {reason}")


class Message(BaseModel):
    """Base of every bus message."""

    model_config = ConfigDict(frozen=True, extra="forbid", strict=True, allow_inf_nan=False, populate_by_name=True)

    SCHEMA: ClassVar[int] = 1
    MAX_BYTES: ClassVar[int] = DEFAULT_MAX_BYTES

    schema_: int = Field(1, alias="schema", description="schema version of this message")
    robot_id: Name = "walker1"
    stamp_s: Annotated[float, Field(ge=0.0, allow_inf_nan=False)] = Field(default_factory=time.time)

    @model_validator(mode="after")
    def _check_schema(self) -> Message:
        if self.schema_ != type(self).SCHEMA:
            raise ValueError(f"unknown schema version {self.schema_} (expected {type(self).SCHEMA})")
        return self


# ----------------------------------------------------------------------------- plumbing
class Heartbeat(Message):
    service: Name
    pid: int = Field(ge=0)
    seq: Seq
    state: Literal["starting", "running", "stopping"] = "running"


class ServiceStatus(Message):
    service: Name
    state: str = Field(max_length=64)
    uptime_s: NonNeg
    counters: dict[str, Annotated[int, Field(ge=0)]] = Field(default_factory=dict)
    info: dict[str, str] = Field(default_factory=dict)


# ----------------------------------------------------------------------------- motor bridge
class Odometry(Message):
    """Rear-wheel odometry increments since the previous sample (passive rear wheels)."""

    seq: Seq
    dt_s: Annotated[float, Field(gt=0.0, le=10.0, allow_inf_nan=False)]
    d_left_m: Annotated[float, Field(ge=-10.0, le=10.0, allow_inf_nan=False)]
    d_right_m: Annotated[float, Field(ge=-10.0, le=10.0, allow_inf_nan=False)]
    ticks_left: int = 0
    ticks_right: int = 0


class WheelState(Message):
    """Front steerable wheels: angles, rates, the person's steering effort (if measured)."""

    seq: Seq
    alpha_left_rad: Annotated[float, Field(ge=-math.pi, le=math.pi, allow_inf_nan=False)]
    alpha_right_rad: Annotated[float, Field(ge=-math.pi, le=math.pi, allow_inf_nan=False)]
    alpha_rate_left_rps: Finite = 0.0
    alpha_rate_right_rps: Finite = 0.0
    effort_left_nm: Torque | None = None
    effort_right_nm: Torque | None = None


class MotorState(Message):
    seq: Seq
    state: Literal["ok", "stale", "idle", "fault"]
    driver: Name
    applied_left_nm: Torque
    applied_right_nm: Torque
    last_command_seq: int = -1
    rejected: int = Field(0, ge=0)
    cmd_latency_ms: Finite = Field(
        -1.0, description="odometry publication → command reception, for a command accepted since the last state; -1 if none")
    matched_total: int = Field(0, ge=0, description="commands traced back to an odometry sample")
    dropped_total: int = Field(0, ge=0, description="odometry samples skipped by the command stream")


class MarkerObservation(Message):
    """A floor marker seen by the camera: the marker's pose in the robot frame."""

    marker_id: int = Field(ge=0, lt=100000)
    dx_m: Annotated[float, Field(ge=-20.0, le=20.0, allow_inf_nan=False)]
    dy_m: Annotated[float, Field(ge=-20.0, le=20.0, allow_inf_nan=False)]
    dtheta_rad: Annotated[float, Field(ge=-2 * math.pi, le=2 * math.pi, allow_inf_nan=False)]
    sigma_m: Annotated[float, Field(gt=0.0, le=10.0, allow_inf_nan=False)] = 0.03
    sigma_rad: Annotated[float, Field(gt=0.0, le=10.0, allow_inf_nan=False)] = 0.03


# ----------------------------------------------------------------------------- localiser
class Pose(Message):
    seq: Seq
    x_m: Annotated[float, Field(ge=-1e5, le=1e5, allow_inf_nan=False)]
    y_m: Annotated[float, Field(ge=-1e5, le=1e5, allow_inf_nan=False)]
    theta_rad: Finite
    cov: list[Finite] = Field(default_factory=lambda: [0.0] * 9, min_length=9, max_length=9)
    v_mps: Annotated[float, Field(ge=-20.0, le=20.0, allow_inf_nan=False)] = 0.0
    omega_rps: Annotated[float, Field(ge=-50.0, le=50.0, allow_inf_nan=False)] = 0.0
    odom_seq: int = -1
    odom_stamp_s: NonNeg = 0.0
    epoch: int = Field(0, ge=0, lt=2**63, description="initial poses the localiser has taken since it started: a new "
                       "epoch restarts the live path (reconstructor)")


class InitialPose(Message):
    """Where the walker is: the localiser resets its filter to this pose (``pose/initial``).

    Sent by the API (``POST /robots/{id}/pose``, validated against the map) or, on an open bus, by any
    client. The localiser rejects and counts one that is old or from the future
    (``localiser.initial_pose_max_age_s``), for another map (``map_hash``, empty = not checked), or not in
    the free space of its map."""

    x_m: Annotated[float, Field(ge=-1e5, le=1e5, allow_inf_nan=False)]
    y_m: Annotated[float, Field(ge=-1e5, le=1e5, allow_inf_nan=False)]
    theta_rad: Annotated[float, Field(ge=-100.0, le=100.0, allow_inf_nan=False)]
    sigma_m: Annotated[float, Field(gt=0.0, le=10.0, allow_inf_nan=False)] = Field(
        0.1, description="standard deviation of x and y (a click on a map: 0.1 m)")
    sigma_rad: Annotated[float, Field(gt=0.0, le=10.0, allow_inf_nan=False)] = Field(
        0.1, description="standard deviation of the heading")
    map_hash: str = Field("", max_length=128, description="content hash of the map the pose is on ('' = not checked)")
    source: str = Field("", max_length=64, description="who set it (api, a tool …)")


class PoseHistory(Message):
    """The localiser's recent poses (reply of the ``pose/history`` queryable), oldest first."""

    MAX_BYTES: ClassVar[int] = 4 * DEFAULT_MAX_BYTES
    t_s: list[NonNeg] = Field(max_length=20000)
    x_m: list[Finite] = Field(max_length=20000)
    y_m: list[Finite] = Field(max_length=20000)
    theta_rad: list[Finite] = Field(max_length=20000)

    @model_validator(mode="after")
    def _lengths(self) -> PoseHistory:
        if not (len(self.t_s) == len(self.x_m) == len(self.y_m) == len(self.theta_rad)):
            raise ValueError("t_s, x_m, y_m and theta_rad differ in length")
        return self


# ----------------------------------------------------------------------------- reconstructor
class PathWindow(Message):
    """The latest window of the live path: 5×n features, row-major ([x…], [y…], [cos…], [sin…], [κ…])."""

    seq: Seq
    n: int = Field(ge=2, le=256)
    features: list[Annotated[float, Field(ge=-1e4, le=1e4, allow_inf_nan=False)]] = Field(max_length=5 * 256)
    s_m: NonNeg
    t_s: NonNeg
    x_m: Finite
    y_m: Finite
    mission_id: str | None = Field(None, max_length=64)
    odom_seq: int = -1
    odom_stamp_s: NonNeg = 0.0

    @model_validator(mode="after")
    def _shape(self) -> PathWindow:
        if len(self.features) != 5 * self.n:
            raise ValueError(f"features has {len(self.features)} values, expected 5×n = {5 * self.n}")
        return self


# ----------------------------------------------------------------------------- classifier
class Confidence(Message):
    seq: Seq
    window_seq: int = -1
    p_left: Prob
    p_right: Prob
    p_straight: Prob
    latent: list[Finite] = Field(max_length=64)
    x_m: Finite = 0.0
    y_m: Finite = 0.0
    s_m: NonNeg = 0.0
    odom_seq: int = -1
    odom_stamp_s: NonNeg = 0.0

    @model_validator(mode="after")
    def _sum(self) -> Confidence:
        total = self.p_left + self.p_right + self.p_straight
        if abs(total - 1.0) > 1e-3:
            raise ValueError(f"probabilities sum to {total}, expected 1")
        return self

    def p(self, cls: str) -> float:
        return {"left": self.p_left, "right": self.p_right, "straight": self.p_straight}[cls]


class ClassifyRequest(Message):
    MAX_BYTES: ClassVar[int] = 8 * DEFAULT_MAX_BYTES
    n: int = Field(ge=2, le=256)
    windows: list[list[Annotated[float, Field(ge=-1e4, le=1e4, allow_inf_nan=False)]]] = Field(max_length=20000)

    @model_validator(mode="after")
    def _shape(self) -> ClassifyRequest:
        for i, w in enumerate(self.windows):
            if len(w) != 5 * self.n:
                raise ValueError(f"window {i} has {len(w)} values, expected {5 * self.n}")
        return self


class ClassifyReply(Message):
    MAX_BYTES: ClassVar[int] = 8 * DEFAULT_MAX_BYTES
    probabilities: list[list[Prob]]
    latents: list[list[Finite]]
    model: str = ""
    error: str | None = None


# ----------------------------------------------------------------------------- missions
class AcceptedMode(BaseModel):
    """A goal-directed behaviour mode of a cell: its class and direction of travel."""

    model_config = ConfigDict(frozen=True, extra="forbid", strict=True, allow_inf_nan=False)

    cls: ClassName
    theta_rad: Finite


class CellReference(BaseModel):
    """The route reference of one behavioural-map cell."""

    model_config = ConfigDict(frozen=True, extra="forbid", strict=True, allow_inf_nan=False)

    ix: int = Field(ge=0, lt=100000)
    iy: int = Field(ge=0, lt=100000)
    cls: ClassName
    theta_rad: Finite
    kappa_1pm: Annotated[float, Field(ge=-100.0, le=100.0, allow_inf_nan=False)]
    z: list[Finite] = Field(default_factory=list, max_length=64)
    support: NonNeg = 0.0
    distance_cells: int = Field(0, ge=0, description="0 on the route; k = inherited from a route cell k cells away")
    accepted: list[AcceptedMode] = Field(
        default_factory=list, max_length=16,
        description="the cell's goal-directed behaviour modes (empty = cls only): ε sums the confidence of the classes "
        "of those whose heading matches the walker's",
    )


class Mission(Message):
    MAX_BYTES: ClassVar[int] = 8 * DEFAULT_MAX_BYTES
    mission_id: str = Field(min_length=1, max_length=64)
    map_hash: str = Field(max_length=128)
    bmap_id: str = Field("", max_length=128)
    goal_x_m: Finite
    goal_y_m: Finite
    cell_m: Annotated[float, Field(gt=0.0, le=100.0, allow_inf_nan=False)]
    origin_x_m: Finite
    origin_y_m: Finite
    route_x_m: list[Finite] = Field(max_length=200000)
    route_y_m: list[Finite] = Field(max_length=200000)
    route_theta_rad: list[Finite] = Field(default_factory=list, max_length=200000)
    route_kappa_1pm: list[Finite] = Field(default_factory=list, max_length=200000)
    cells: list[CellReference] = Field(max_length=200000)
    danger_zones: list[list[list[Finite]]] = Field(default_factory=list, max_length=1000)
    goal_tolerance_m: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] = DEFAULT_GOAL_TOLERANCE_M

    @model_validator(mode="after")
    def _route(self) -> Mission:
        if len(self.route_x_m) != len(self.route_y_m):
            raise ValueError("route_x_m and route_y_m differ in length")
        for name in ("route_theta_rad", "route_kappa_1pm"):
            v = getattr(self, name)
            if v and len(v) != len(self.route_x_m):
                raise ValueError(f"{name} length differs from the route's")
        return self


class MissionCancel(Message):
    mission_id: str = Field(min_length=1, max_length=64)


Speed = Annotated[float, Field(ge=-10.0, le=10.0, allow_inf_nan=False)]


class DynamicObstacle(Message):
    """A moving obstacle (a tracked person) in the map frame: position, velocity and their covariance.

    ``cov`` is the 4×4 covariance of (x, y, vx, vy), row-major (16 values), or empty when unknown. The
    controller keeps it for ``ttl_s`` (capped by ``controller.obstacle_max_ttl_s``) unless updated."""

    obstacle_id: str = Field(min_length=1, max_length=64)
    x_m: Finite
    y_m: Finite
    radius_m: Annotated[float, Field(gt=0.0, le=10.0, allow_inf_nan=False)]
    ttl_s: Annotated[float, Field(ge=0.0, le=3600.0, allow_inf_nan=False)] = 2.0
    vx_mps: Speed = 0.0
    vy_mps: Speed = 0.0
    cov: list[Annotated[float, Field(ge=-1e4, le=1e4, allow_inf_nan=False)]] = Field(default_factory=list, max_length=16)
    source: str = Field("", max_length=32)

    @model_validator(mode="after")
    def _cov(self) -> DynamicObstacle:
        if len(self.cov) not in (0, 16):
            raise ValueError(f"cov has {len(self.cov)} values, expected 16 (4×4 of x, y, vx, vy) or none")
        if self.cov and min(self.cov[0], self.cov[5], self.cov[10], self.cov[15]) < 0:
            raise ValueError("cov has a negative variance on its diagonal")
        return self


class LaserScan(Message):
    """A planar range scan (a LiDAR driver, or the simulator's laser): one range per beam angle.

    Angles are in the sensor frame (0 = the sensor's forward axis, CCW positive); the sensor sits at
    (``sensor_x_m``, ``sensor_y_m``, ``sensor_theta_rad``) in the robot frame (rear-axle midpoint, x
    forward). A range outside [``range_min_m``, ``range_max_m``) is no return."""

    MAX_BYTES: ClassVar[int] = DEFAULT_MAX_BYTES
    seq: Seq
    angles_rad: list[Annotated[float, Field(ge=-2 * math.pi, le=2 * math.pi, allow_inf_nan=False)]] = Field(max_length=8192)
    ranges_m: list[Annotated[float, Field(ge=0.0, le=1000.0, allow_inf_nan=False)]] = Field(max_length=8192)
    range_min_m: Annotated[float, Field(ge=0.0, le=100.0, allow_inf_nan=False)] = 0.05
    range_max_m: Annotated[float, Field(gt=0.0, le=1000.0, allow_inf_nan=False)] = 30.0
    sensor_x_m: Annotated[float, Field(ge=-5.0, le=5.0, allow_inf_nan=False)] = 0.0
    sensor_y_m: Annotated[float, Field(ge=-5.0, le=5.0, allow_inf_nan=False)] = 0.0
    sensor_theta_rad: Annotated[float, Field(ge=-2 * math.pi, le=2 * math.pi, allow_inf_nan=False)] = 0.0

    @model_validator(mode="after")
    def _shape(self) -> LaserScan:
        if len(self.angles_rad) != len(self.ranges_m):
            raise ValueError(f"{len(self.angles_rad)} angles but {len(self.ranges_m)} ranges")
        if self.range_min_m >= self.range_max_m:
            raise ValueError("range_min_m must be below range_max_m")
        return self


# ----------------------------------------------------------------------------- controller
class SteeringCommand(Message):
    seq: Seq
    torque_left_nm: Torque
    torque_right_nm: Torque
    mode: GuidanceMode
    mission_id: str | None = Field(None, max_length=64)
    odom_seq: int = -1
    odom_stamp_s: NonNeg = 0.0


class ControllerDiagnostics(Message):
    seq: Seq
    mode: GuidanceMode
    mission_id: str | None = Field(None, max_length=64)
    cell_ix: int = -1
    cell_iy: int = -1
    ref_class: ClassName | None = None
    theta_ref_rad: Finite = 0.0
    kappa_ref_1pm: Finite = 0.0
    epsilon: Prob = 0.0
    lambda_: Prob = Field(0.0, alias="lambda")
    e_alpha_left_rad: Finite = 0.0
    e_alpha_right_rad: Finite = 0.0
    e_beta_left_rad: Finite = 0.0
    e_beta_right_rad: Finite = 0.0
    torque_left_nm: Torque = 0.0
    torque_right_nm: Torque = 0.0
    deviation_m: NonNeg = 0.0
    in_danger_zone: bool = False
    reason: str = Field("", max_length=200)
    x_m: Finite = 0.0
    y_m: Finite = 0.0
    theta_rad: Finite = 0.0
    obstacles: int = Field(0, ge=0, description="dynamic obstacles the guidance keeps")
    detour_id: str | None = Field(None, max_length=200,
                                  description="the obstacles the reference's detour avoids (comma-separated)")
    obstacle_distance_m: Finite = Field(-1.0, description="walker (rear axle) to the nearest obstacle's centre; -1 = none")


# ----------------------------------------------------------------------------- recorder
class SnapshotRequest(Message):
    """Ask the recorder to write its ring buffer (the last ``record.snapshot_s`` seconds) to a file
    (payload of a query on ``record/snapshot``)."""

    reason: str = Field("api", min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_\-.:]+$")
    note: str = Field("", max_length=500)


class SnapshotReply(Message):
    """The recorder's answer: the snapshot file it writes (atomically: the name appears complete)."""

    path: str = Field("", max_length=4096)
    messages: int = Field(0, ge=0)
    start_s: NonNeg = 0.0
    end_s: NonNeg = 0.0
    error: str | None = Field(None, max_length=500)


# ----------------------------------------------------------------------------- simulation
class PersonState(Message):
    """Ground truth from the simulator (for evaluation only; services never use it)."""

    seq: Seq
    profile: str = Field(max_length=64)
    x_m: Finite
    y_m: Finite
    theta_rad: Finite
    speed_mps: Finite
    effort_left_nm: Finite = 0.0
    effort_right_nm: Finite = 0.0
    alpha_left_rad: Finite = 0.0
    alpha_right_rad: Finite = 0.0


class SimPedestrians(Message):
    """Ground truth of the simulated world's other people (evaluation and the simulated range sensor only)."""

    seq: Seq
    t_s: Finite = Field(0.0, description="simulated time since the person started walking")
    ids: list[Name] = Field(default_factory=list, max_length=256)
    x_m: list[Finite] = Field(default_factory=list, max_length=256)
    y_m: list[Finite] = Field(default_factory=list, max_length=256)
    vx_mps: list[Speed] = Field(default_factory=list, max_length=256)
    vy_mps: list[Speed] = Field(default_factory=list, max_length=256)
    radius_m: list[Annotated[float, Field(gt=0.0, le=5.0, allow_inf_nan=False)]] = Field(default_factory=list, max_length=256)
    roles: list[Literal["crossing", "oncoming", "along"]] = Field(default_factory=list, max_length=256,
                                                                  description="their walk relative to the person's path")

    @model_validator(mode="after")
    def _lengths(self) -> SimPedestrians:
        n = len(self.ids)
        if not all(len(getattr(self, f)) == n for f in ("x_m", "y_m", "vx_mps", "vy_mps", "radius_m")):
            raise ValueError("ids, x_m, y_m, vx_mps, vy_mps and radius_m differ in length")
        if self.roles and len(self.roles) != n:
            raise ValueError("roles differ in length from ids")
        return self


class SimEvent(Message):
    kind: Literal["collision", "goal", "start", "stop", "reset", "pedestrian"]
    x_m: Finite = 0.0
    y_m: Finite = 0.0
    detail: str = Field("", max_length=200)


ALL_MESSAGES: tuple[type[Message], ...] = (
    Heartbeat, ServiceStatus, Odometry, WheelState, MotorState, MarkerObservation, Pose, InitialPose, PoseHistory,
    PathWindow, Confidence, ClassifyRequest, ClassifyReply, Mission, MissionCancel, DynamicObstacle, LaserScan,
    SteeringCommand, ControllerDiagnostics, SnapshotRequest, SnapshotReply, PersonState, SimPedestrians, SimEvent,
)  # fmt: skip

# ----------------------------------------------------------------------------- codec
M = TypeVar("M", bound=Message)


def encode(model: Message) -> bytes:
    """msgpack map of the model's fields (by alias: ``schema``, ``lambda``)."""
    return msgpack.packb(model.model_dump(mode="python", by_alias=True), use_bin_type=True)


def decode(payload: bytes | bytearray | memoryview, model: type[M], *, max_bytes: int | None = None) -> M:
    """Decode ``payload`` into ``model``; raises :class:`DecodeError` and nothing else."""
    name = getattr(model, "__name__", str(model))
    try:
        data = bytes(payload)
    except Exception as exc:  # noqa: BLE001
        raise DecodeError(name, f"payload is not bytes ({type(payload).__name__})") from exc
    cap = max_bytes if max_bytes is not None else model.MAX_BYTES
    if len(data) > cap:
        raise DecodeError(name, f"payload of {len(data)} bytes exceeds the {cap}-byte cap")
    if not data:
        raise DecodeError(name, "empty payload")
    try:
        obj = msgpack.unpackb(data, raw=False, strict_map_key=True, use_list=True)
    except Exception as exc:  # noqa: BLE001 - msgpack raises many types
        raise DecodeError(name, f"malformed msgpack ({type(exc).__name__}: {exc})") from None
    if not isinstance(obj, dict):
        raise DecodeError(name, f"expected a msgpack map, got {type(obj).__name__}")
    version = obj.get("schema")
    if type(version) is not int:
        raise DecodeError(name, "missing or non-integer 'schema' version")
    if version != model.SCHEMA:
        raise DecodeError(name, f"unknown schema version {version} (expected {model.SCHEMA})")
    try:
        return model.model_validate(obj)
    except ValidationError as exc:
        errs = exc.errors(include_url=False)
        first = errs[0] if errs else {"loc": (), "msg": str(exc)}
        loc = ".".join(str(p) for p in first.get("loc", ()))
        more = f" (+{len(errs) - 1} more)" if len(errs) > 1 else ""
        raise DecodeError(name, f"{loc or 'message'}: {first.get('msg')}{more}") from None
    except Exception as exc:  # noqa: BLE001 - e.g. RecursionError on absurd nesting
        raise DecodeError(name, f"invalid content ({type(exc).__name__})") from None


def now() -> float:
    return time.time()


def to_dict(model: Message) -> dict[str, Any]:
    return model.model_dump(mode="json", by_alias=True)
