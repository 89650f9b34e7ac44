"""The API's bus side: what the HTTP routes know about robots, and how missions leave.

:class:`BusBridge` subscribes (for every robot, by wildcard) to ``pose``, ``controller/diag``,
``motor/state``, ``confidence``, ``status/*`` and the liveliness tokens ``alive/*``, keeps the
latest of each per robot in a :class:`RobotStates`, publishes :class:`Mission` / :class:`MissionCancel` on
``humanav/<robot>/mission``
and ``…/mission/cancel`` and :class:`InitialPose` on ``…/pose/initial``, and asks the recorder for
snapshots (a query on ``…/record/snapshot``).

Routes only use the small :class:`Bridge` interface, so unit tests inject a double for the
bus side (:class:`NullBridge` is one that never sees anything and drops what it publishes).
A sample whose ``robot_id`` differs from the robot in its key is counted as rejected.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Protocol

from shared.bus.keys import PREFIX, Keys
from shared.bus.messages import (
    Confidence,
    ControllerDiagnostics,
    DecodeError,
    InitialPose,
    Message,
    Mission,
    MissionCancel,
    MotorState,
    Pose,
    ServiceStatus,
    SnapshotReply,
    SnapshotRequest,
    decode,
    encode,
)

log = logging.getLogger("humanav.api.bus")


@dataclass
class RobotState:
    """The latest of everything seen for one robot (``*_rx`` = monotonic receive time)."""

    robot_id: str
    configured: bool = False
    pose: Pose | None = None
    pose_rx: float = 0.0
    diag: ControllerDiagnostics | None = None
    diag_rx: float = 0.0
    motor: MotorState | None = None
    motor_rx: float = 0.0
    confidence: Confidence | None = None
    confidence_rx: float = 0.0
    services: set[str] = field(default_factory=set)
    statuses: dict[str, ServiceStatus] = field(default_factory=dict)
    seen: bool = False
    version: int = 0  # +1 at every update of this robot (the status cache keys on it)


class RobotStates:
    """Thread-safe per-robot latest state (shared by the real bridge and test doubles)."""

    def __init__(self, configured: list[str] | tuple[str, ...] = ()) -> None:
        self._lock = threading.Lock()
        self._robots: dict[str, RobotState] = {r: RobotState(r, configured=True) for r in configured}
        self.version = 0

    def _get(self, robot_id: str) -> RobotState:
        st = self._robots.get(robot_id)
        if st is None:
            st = self._robots[robot_id] = RobotState(robot_id)
        return st

    def update(self, robot_id: str, msg: Message) -> None:
        now = time.monotonic()
        with self._lock:
            st = self._get(robot_id)
            st.seen = True
            if isinstance(msg, Pose):
                st.pose, st.pose_rx = msg, now
            elif isinstance(msg, ControllerDiagnostics):
                st.diag, st.diag_rx = msg, now
            elif isinstance(msg, MotorState):
                st.motor, st.motor_rx = msg, now
            elif isinstance(msg, Confidence):
                st.confidence, st.confidence_rx = msg, now
            elif isinstance(msg, ServiceStatus):
                st.statuses[msg.service] = msg
            st.version += 1
            self.version += 1

    def liveliness(self, robot_id: str, service: str, alive: bool) -> None:
        with self._lock:
            st = self._get(robot_id)
            st.seen = True
            if alive:
                st.services.add(service)
            else:
                st.services.discard(service)
            st.version += 1
            self.version += 1

    def version_of(self, robot_id: str) -> int | None:
        """The robot's update counter (None: neither configured nor seen): cheaper than :meth:`get`."""
        with self._lock:
            st = self._robots.get(robot_id)
            return None if st is None or not (st.seen or st.configured) else st.version

    def robots(self) -> list[str]:
        with self._lock:
            return sorted(r for r, s in self._robots.items() if s.configured or s.seen)

    def get(self, robot_id: str) -> RobotState | None:
        """A copy of the robot's state, or None if the robot is neither configured nor seen."""
        with self._lock:
            st = self._robots.get(robot_id)
            if st is None:
                return None
            return RobotState(
                robot_id=st.robot_id, configured=st.configured, pose=st.pose, pose_rx=st.pose_rx, diag=st.diag,
                diag_rx=st.diag_rx, motor=st.motor, motor_rx=st.motor_rx, confidence=st.confidence,
                confidence_rx=st.confidence_rx, services=set(st.services), statuses=dict(st.statuses), seen=st.seen,
                version=st.version,
            )  # fmt: skip


class Bridge(Protocol):
    """What the routes need from the bus."""

    states: RobotStates

    @property
    def connected(self) -> bool: ...

    def publish_mission(self, mission: Mission) -> None: ...

    def publish_cancel(self, cancel: MissionCancel) -> None: ...

    def publish_initial_pose(self, pose: InitialPose) -> None: ...

    def request_snapshot(self, request: SnapshotRequest, timeout: float) -> SnapshotReply | None:
        """The recorder's reply, or None when no recorder answered within ``timeout`` seconds."""
        ...


class NullBridge:
    """No bus: robots are only the configured ones, nothing is ever seen, publications are dropped."""

    def __init__(self, robots: list[str] | tuple[str, ...] = ("walker1",)) -> None:
        self.states = RobotStates(robots)
        self.published: list[Message] = []

    @property
    def connected(self) -> bool:
        return False

    def publish_mission(self, mission: Mission) -> None:
        self.published.append(mission)

    def publish_cancel(self, cancel: MissionCancel) -> None:
        self.published.append(cancel)

    def publish_initial_pose(self, pose: InitialPose) -> None:
        self.published.append(pose)

    def request_snapshot(self, request: SnapshotRequest, timeout: float) -> SnapshotReply | None:
        return None  # no bus, no recorder


_TOPICS: tuple[tuple[str, type[Message]], ...] = (
    ("pose", Pose),
    ("controller/diag", ControllerDiagnostics),
    ("motor/state", MotorState),
    ("confidence", Confidence),
    ("status/*", ServiceStatus),
)


class BusBridge:
    """The real bridge over an open :class:`shared.bus.session.Bus` (the api service's session)."""

    def __init__(self, bus: Any, robots: list[str] | tuple[str, ...] = ("walker1",)) -> None:
        self.bus = bus
        self.states = RobotStates(robots)
        self._pubs: dict[tuple[str, str], Any] = {}
        self._lock = threading.Lock()
        self._decls: list[Any] = []
        self._active: dict[str, Mission] = {}  # robot → the mission in force (re-sent to restarted services)

    @property
    def connected(self) -> bool:
        return self.bus is not None

    def start(self) -> BusBridge:
        session = self.bus.session
        for topic, model in _TOPICS:
            key = f"{PREFIX}/*/{topic}"
            self._decls.append(session.declare_subscriber(key, self._handler(topic.removesuffix("/*"), model)))
        self._decls.append(self.bus.watch_liveliness(f"{PREFIX}/*/alive/*", self._on_alive))
        return self

    def _handler(self, topic: str, model: type[Message]) -> Any:
        counters = self.bus.counters

        def on_sample(sample: Any) -> None:
            key = str(sample.key_expr)
            parts = key.split("/")
            robot = parts[1] if len(parts) > 2 else ""
            try:
                msg = decode(sample.payload.to_bytes(), model)
                if msg.robot_id != robot:
                    raise DecodeError(model.__name__, f"robot_id {msg.robot_id!r} does not match the key {key!r}")
            except DecodeError as exc:
                counters.inc(f"rejected.{topic}")
                log.debug("dropped bad message on %s: %s", key, exc.reason)
                return
            except Exception:  # noqa: BLE001 - bad input never kills the API
                counters.inc(f"rejected.{topic}")
                return
            counters.inc(f"received.{topic}")
            self.states.update(robot, msg)

        return on_sample

    def _on_alive(self, key: str, alive: bool) -> None:
        parts = key.split("/")
        if len(parts) == 4 and parts[0] == PREFIX and parts[2] == "alive":
            self.states.liveliness(parts[1], parts[3], alive)
            if alive and parts[3] in ("controller", "reconstructor"):
                # a (re)started controller or reconstructor has no mission: send it the one in force
                with self._lock:
                    m = self._active.get(parts[1])
                if m is not None:
                    with contextlib.suppress(Exception):
                        self._publisher(m.robot_id, "mission", Mission).put(m)
                        self.bus.counters.inc("mission.resent")

    def _publisher(self, robot_id: str, which: str, model: type[Message]) -> Any:
        with self._lock:
            k = (robot_id, which)
            if k not in self._pubs:
                keys = Keys(robot_id)
                self._pubs[k] = self.bus.publisher(getattr(keys, which), model, drop=False)
            return self._pubs[k]

    def publish_mission(self, mission: Mission) -> None:
        with self._lock:
            self._active[mission.robot_id] = mission
        self._publisher(mission.robot_id, "mission", Mission).put(mission)

    def publish_cancel(self, cancel: MissionCancel) -> None:
        with self._lock:
            m = self._active.get(cancel.robot_id)
            if m is not None and cancel.mission_id in (m.mission_id, "*"):
                self._active.pop(cancel.robot_id, None)
        self._publisher(cancel.robot_id, "mission_cancel", MissionCancel).put(cancel)

    def publish_initial_pose(self, pose: InitialPose) -> None:
        self._publisher(pose.robot_id, "initial_pose", InitialPose).put(pose)

    def request_snapshot(self, request: SnapshotRequest, timeout: float) -> SnapshotReply | None:
        key = Keys(request.robot_id).record_snapshot
        try:
            replies = list(self.bus.session.get(key, payload=encode(request), timeout=timeout))
        except Exception as exc:  # noqa: BLE001 - no route, session closing …: as if nobody answered
            log.info("snapshot query on %s failed: %s", key, exc)
            return None
        for r in replies:
            if r.ok is None:
                continue
            try:
                reply = decode(r.ok.payload.to_bytes(), SnapshotReply)
            except DecodeError:
                self.bus.counters.inc("rejected.record/snapshot")
                continue
            if reply.robot_id == request.robot_id:
                return reply
        return None

    def close(self) -> None:
        for d in self._decls:
            with contextlib.suppress(Exception):
                d.undeclare()
        self._decls.clear()
