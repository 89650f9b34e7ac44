"""Which message model travels on which key, and its JSON Schema (recordings, exports, tools).

:func:`model_for_key` maps ``humanav/<robot>/<topic>`` to the :mod:`shared.bus.messages` model published
there (``heartbeat/<service>`` → Heartbeat, …) or None for a key no humanav process publishes.
:func:`json_schema` is the model's pydantic JSON Schema (draft 2020-12, by alias: the msgpack map keys),
which is what an MCAP channel carries as its ``jsonschema`` schema.
"""

from __future__ import annotations

import json
from functools import cache, lru_cache
from typing import Any

from shared.bus import messages as M
from shared.bus.keys import PREFIX, Keys

#: Keys attribute → model of every data topic that carries a message (queryables carry their replies).
_BY_ATTR: dict[str, type[M.Message]] = {
    "odometry": M.Odometry, "wheels": M.WheelState, "motor_state": M.MotorState, "markers": M.MarkerObservation,
    "pose": M.Pose, "control_pose": M.Pose, "initial_pose": M.InitialPose, "window": M.PathWindow, "confidence": M.Confidence,
    "steering": M.SteeringCommand, "controller_diag": M.ControllerDiagnostics, "mission": M.Mission,
    "mission_cancel": M.MissionCancel, "obstacles": M.DynamicObstacle, "sim_person": M.PersonState,
    "sim_event": M.SimEvent,
}  # fmt: skip
#: first topic segment of the per-service keys → model
_BY_PREFIX: dict[str, type[M.Message]] = {"heartbeat": M.Heartbeat, "status": M.ServiceStatus}


@lru_cache(maxsize=1)
def topic_models() -> dict[str, type[M.Message]]:
    """``odometry`` → Odometry, ``motor/state`` → MotorState, … (topics without the robot prefix)."""
    keys = Keys("X")
    return {getattr(keys, a).split("/", 2)[2]: m for a, m in _BY_ATTR.items()}


def topic_of_key(key: str) -> str | None:
    """``humanav/walker1/motor/state`` → ``motor/state``; None when the key is not a humanav key."""
    parts = key.split("/", 2)
    if len(parts) != 3 or parts[0] != PREFIX:
        return None
    return parts[2]


def robot_of_key(key: str) -> str | None:
    parts = key.split("/", 2)
    return parts[1] if len(parts) == 3 and parts[0] == PREFIX else None


def model_for_key(key: str) -> type[M.Message] | None:
    """The message model published on ``key`` (None: not a known humanav topic)."""
    topic = topic_of_key(key)
    if topic is None:
        return None
    m = topic_models().get(topic)
    if m is not None:
        return m
    head, _, rest = topic.partition("/")
    return _BY_PREFIX.get(head) if rest and "/" not in rest else None


def _inline(node: Any, defs: dict[str, Any]) -> Any:
    if isinstance(node, dict):
        ref = node.get("$ref")
        if isinstance(ref, str) and ref.startswith("#/$defs/"):
            target = _inline(defs[ref.removeprefix("#/$defs/")], defs)
            return {**target, **{k: _inline(v, defs) for k, v in node.items() if k != "$ref"}}
        return {k: _inline(v, defs) for k, v in node.items() if k != "$defs"}
    if isinstance(node, list):
        return [_inline(v, defs) for v in node]
    return node


@cache
def json_schema(model: type[M.Message]) -> dict[str, Any]:
    """The pydantic JSON Schema of ``model`` as its msgpack/JSON maps are keyed (aliases: ``schema``, ``lambda``),
    self-contained: nested models (a Mission's cells) inlined, no ``$ref`` (viewers that read a channel's
    schema, Foxglove among them, need no reference resolution; no humanav model is recursive)."""
    raw = model.model_json_schema(by_alias=True, mode="serialization")
    schema = _inline(raw, raw.get("$defs", {}))
    schema.setdefault("$schema", "https://json-schema.org/draft/2020-12/schema")
    return schema


def json_schema_bytes(model: type[M.Message]) -> bytes:
    return json.dumps(json_schema(model), separators=(",", ":"), sort_keys=True).encode()


def schema_name(model: type[M.Message]) -> str:
    return f"humanav.{model.__name__}"


#: the schema of a channel whose model is unknown: any JSON object
ANY_OBJECT_SCHEMA: dict[str, Any] = {"$schema": "https://json-schema.org/draft/2020-12/schema", "type": "object"}
