"""Malformed-payload generator for the reliability suite (every payload must be rejected).

For a message model it yields payloads of five families, each guaranteed to fail
``shared.bus.messages.decode`` for that model (checked by :func:`is_rejected`):

- ``bytes``: random bytes (never a valid msgpack map of the model);
- ``shape``: valid msgpack of the wrong shape (lists, scalars, maps missing fields or with
  unknown ones, wrong types);
- ``value``: a valid message with one numeric field replaced by NaN, ±inf or an
  out-of-range number;
- ``huge``: a valid message with an array field blown up past the size cap, or a huge string;
- ``robot``: a valid message for another robot id (rejected by the bus for this robot).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import msgpack
import numpy as np

from shared.bus.messages import DecodeError, Message, decode, encode

FAMILIES = ("bytes", "shape", "value", "huge", "robot")


def example(model: type[Message], robot_id: str = "walker1") -> Message:
    """A valid instance of every bus message model."""
    from shared.bus import messages as M

    cell = M.CellReference(ix=1, iy=2, cls="left", theta_rad=0.5, kappa_1pm=0.2, z=[0.1] * 5, support=0.7)
    kw: dict[type, dict[str, Any]] = {
        M.Heartbeat: dict(service="controller", pid=12, seq=3),
        M.ServiceStatus: dict(service="controller", state="running", uptime_s=1.5, counters={"received.pose": 3}),
        M.Odometry: dict(seq=1, dt_s=0.01, d_left_m=0.005, d_right_m=0.006, ticks_left=3, ticks_right=4),
        M.WheelState: dict(seq=1, alpha_left_rad=0.1, alpha_right_rad=0.09, effort_left_nm=0.5),
        M.MotorState: dict(seq=1, state="ok", driver="sim", applied_left_nm=1.0, applied_right_nm=-1.0),
        M.MarkerObservation: dict(marker_id=21, dx_m=0.3, dy_m=-0.1, dtheta_rad=0.2),
        M.Pose: dict(seq=1, x_m=1.0, y_m=2.0, theta_rad=0.3, v_mps=0.5),
        M.InitialPose: dict(x_m=2.0, y_m=10.0, theta_rad=0.0, map_hash="abc", source="api"),
        M.SnapshotRequest: dict(reason="api", note="why"),
        M.SnapshotReply: dict(path="/tmp/x.mcap", messages=3, start_s=1.0, end_s=2.0),
        M.PoseHistory: dict(t_s=[1.0, 2.0], x_m=[0.0, 0.1], y_m=[0.0, 0.0], theta_rad=[0.0, 0.0]),
        M.PathWindow: dict(seq=1, n=12, features=[0.0] * 60, s_m=3.0, t_s=1.0, x_m=1.0, y_m=2.0),
        M.Confidence: dict(seq=1, p_left=0.2, p_right=0.3, p_straight=0.5, latent=[0.0] * 5),
        M.ClassifyRequest: dict(n=12, windows=[[0.0] * 60, [1.0] * 60]),
        M.ClassifyReply: dict(probabilities=[[0.2, 0.3, 0.5]], latents=[[0.0] * 5]),
        M.Mission: dict(mission_id="m1", map_hash="abc", goal_x_m=1.0, goal_y_m=2.0, cell_m=1.0, origin_x_m=0.0,
                        origin_y_m=0.0, route_x_m=[0.0, 1.0], route_y_m=[0.0, 1.0], cells=[cell]),
        M.MissionCancel: dict(mission_id="m1"),
        M.DynamicObstacle: dict(obstacle_id="o1", x_m=1.0, y_m=1.0, radius_m=0.4, vx_mps=0.5, cov=[0.01] * 16),
        M.LaserScan: dict(seq=1, angles_rad=[-0.1, 0.0, 0.1], ranges_m=[2.0, 2.1, 0.0]),
        M.SimPedestrians: dict(seq=1, ids=["p1"], x_m=[1.0], y_m=[2.0], vx_mps=[1.0], vy_mps=[0.0], radius_m=[0.25]),
        M.SteeringCommand: dict(seq=1, torque_left_nm=1.5, torque_right_nm=-0.5, mode="guiding"),
        M.ControllerDiagnostics: dict(seq=1, mode="guiding", ref_class="left", **{"lambda": 0.3}),
        M.PersonState: dict(seq=1, profile="diligent", x_m=1.0, y_m=1.0, theta_rad=0.0, speed_mps=0.6),
        M.SimEvent: dict(kind="collision", detail="wall"),
    }
    return model(robot_id=robot_id, **kw[model])


def is_rejected(payload: bytes, model: type[Message], robot_id: str = "walker1") -> bool:
    try:
        m = decode(payload, model)
    except DecodeError:
        return True
    return m.robot_id != robot_id


def _numeric_fields(d: dict[str, Any]) -> list[str]:
    return [k for k, v in d.items() if isinstance(v, float) and k not in ("stamp_s",)]


def _list_fields(d: dict[str, Any]) -> list[str]:
    return [k for k, v in d.items() if isinstance(v, list)]


def malformed(model: type[Message], valid: Message, rng: np.random.Generator, family: str) -> bytes:
    base = msgpack.unpackb(encode(valid))
    if family == "bytes":
        n = int(rng.integers(0, 256))
        return bytes(rng.integers(0, 256, size=n, dtype=np.uint8))
    if family == "shape":
        choice = int(rng.integers(0, 6))
        if choice == 0:
            return msgpack.packb(list(base.values()))
        if choice == 1:
            return msgpack.packb(float(rng.normal()))
        if choice == 2:  # a required field missing
            d = dict(base)
            d.pop(next(iter(k for k in d if k not in ("schema", "robot_id", "stamp_s")), "schema"), None)
            d.pop("schema", None) if rng.random() < 0.3 else None
            return msgpack.packb(d)
        if choice == 3:  # unknown field
            return msgpack.packb({**base, f"x{int(rng.integers(1e6))}": 1})
        if choice == 4:  # wrong type everywhere
            return msgpack.packb({k: "oops" for k in base})
        return msgpack.packb({**base, "schema": int(rng.integers(2, 1000))})
    if family == "value":
        fields = _numeric_fields(base)
        d = dict(base)
        if not fields:
            d["schema"] = -1
            return msgpack.packb(d)
        k = fields[int(rng.integers(len(fields)))]
        d[k] = [math.nan, math.inf, -math.inf, 1e300, -1e300][int(rng.integers(5))]
        return msgpack.packb(d)
    if family == "huge":
        lists = _list_fields(base)
        d = dict(base)
        if lists and rng.random() < 0.8:
            d[lists[int(rng.integers(len(lists)))]] = [0.0] * (model.MAX_BYTES // 8 + 10)
        else:
            d["robot_id"] = "w" * (model.MAX_BYTES + 10)
        return msgpack.packb(d)
    if family == "robot":
        return encode(valid.model_copy(update={"robot_id": f"intruder{int(rng.integers(1000))}"}))
    raise ValueError(f"unknown family {family!r}; known: {', '.join(FAMILIES)}")


def payloads(model: type[Message], valid: Message, count: int, seed: int = 0) -> Iterator[tuple[str, bytes]]:
    """``count`` rejected payloads for ``model`` cycling through the families."""
    rng = np.random.default_rng(seed)
    i = 0
    produced = 0
    while produced < count:
        fam = FAMILIES[i % len(FAMILIES)]
        i += 1
        p = malformed(model, valid, rng, fam)
        if is_rejected(p, model, valid.robot_id):
            produced += 1
            yield fam, p
