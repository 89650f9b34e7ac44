"""Key-expression registry: every Zenoh key used by humanav, in one place.

Keys are shaped ``humanav/<robot_id>/<topic>``; liveliness tokens are
``humanav/<robot_id>/alive/<service>``. The robot id comes from settings
(``bus.robot_id``, default ``walker1``).

| topic | message (shared.bus.messages) | publisher |
|---|---|---|
| ``odometry`` | Odometry | motor-bridge |
| ``wheels`` | WheelState | motor-bridge |
| ``motor/state`` | MotorState | motor-bridge |
| ``markers`` | MarkerObservation | motor-bridge (sim camera) / camera driver |
| ``pose/control`` | Pose | localiser: each pose first here, for the controller only (the control chain) |
| ``pose`` | Pose | localiser: the same pose ``localiser.public_pose_delay_s`` later, for everyone |
| ``pose/history`` (queryable) | → PoseHistory | localiser |
| ``pose/initial`` | InitialPose | api (or any client on an open bus) |
| ``window`` | PathWindow | reconstructor |
| ``confidence`` | Confidence | classifier |
| ``classify`` (queryable) | ClassifyRequest → ClassifyReply | classifier |
| ``steering`` | SteeringCommand | controller |
| ``controller/diag`` | ControllerDiagnostics | controller |
| ``mission`` | Mission | api (or tests) |
| ``mission/cancel`` | MissionCancel | api (or tests) |
| ``obstacles`` | DynamicObstacle | perception |
| ``scan`` | LaserScan | motor-bridge (sim laser) / LiDAR driver |
| ``record/snapshot`` (queryable) | SnapshotRequest → SnapshotReply | recorder |
| ``sim/person`` | PersonState | sim driver |
| ``sim/pedestrians`` | SimPedestrians | sim driver |
| ``sim/event`` | SimEvent | sim driver |
| ``heartbeat/<service>`` | Heartbeat | every service |
| ``status/<service>`` | ServiceStatus | every service |
| ``alive/<service>`` (liveliness) | — | every service |
"""

from __future__ import annotations

import re
from dataclasses import dataclass

PREFIX = "humanav"
_ID_RE = re.compile(r"^[A-Za-z0-9_\-]+$")


class KeyError_(ValueError):
    """A robot id or service name cannot be used in a key-expression."""


def _check(part: str, what: str) -> str:
    if not _ID_RE.match(part):
        raise KeyError_(f"invalid {what} {part!r}: use letters, digits, '_' or '-' only")
    return part


@dataclass(frozen=True)
class Keys:
    """All key-expressions for one robot."""

    robot_id: str = "walker1"

    def __post_init__(self) -> None:
        _check(self.robot_id, "robot id")

    def _k(self, topic: str) -> str:
        return f"{PREFIX}/{self.robot_id}/{topic}"

    # motor bridge
    @property
    def odometry(self) -> str:
        return self._k("odometry")

    @property
    def wheels(self) -> str:
        return self._k("wheels")

    @property
    def motor_state(self) -> str:
        return self._k("motor/state")

    @property
    def markers(self) -> str:
        return self._k("markers")

    # localiser / reconstructor / classifier
    @property
    def pose(self) -> str:
        return self._k("pose")

    @property
    def control_pose(self) -> str:
        """The controller's copy of each pose, published before ``pose`` (whose other readers then stay off the chain)."""
        return self._k("pose/control")

    @property
    def pose_history(self) -> str:
        return self._k("pose/history")

    @property
    def initial_pose(self) -> str:
        return self._k("pose/initial")

    @property
    def window(self) -> str:
        return self._k("window")

    @property
    def confidence(self) -> str:
        return self._k("confidence")

    @property
    def classify(self) -> str:
        return self._k("classify")

    # controller
    @property
    def steering(self) -> str:
        return self._k("steering")

    @property
    def controller_diag(self) -> str:
        return self._k("controller/diag")

    # missions and world
    @property
    def mission(self) -> str:
        return self._k("mission")

    @property
    def mission_cancel(self) -> str:
        return self._k("mission/cancel")

    @property
    def obstacles(self) -> str:
        return self._k("obstacles")

    # recorder
    @property
    def record_snapshot(self) -> str:
        return self._k("record/snapshot")

    @property
    def scan(self) -> str:
        return self._k("scan")

    @property
    def sim_person(self) -> str:
        return self._k("sim/person")

    @property
    def sim_pedestrians(self) -> str:
        return self._k("sim/pedestrians")

    @property
    def sim_event(self) -> str:
        return self._k("sim/event")

    # service plumbing
    def heartbeat(self, service: str) -> str:
        return self._k(f"heartbeat/{_check(service, 'service name')}")

    @property
    def heartbeat_all(self) -> str:
        return self._k("heartbeat/*")

    def status(self, service: str) -> str:
        return self._k(f"status/{_check(service, 'service name')}")

    @property
    def status_all(self) -> str:
        return self._k("status/*")

    def alive(self, service: str) -> str:
        return self._k(f"alive/{_check(service, 'service name')}")

    @property
    def alive_all(self) -> str:
        return self._k("alive/*")

    @staticmethod
    def service_from_alive(key: str) -> str:
        """``humanav/walker1/alive/controller`` → ``controller``."""
        return key.rsplit("/", 1)[-1]

    def all_data_keys(self) -> dict[str, str]:
        """topic name → key-expression for every data topic (ACL generation, fuzzing)."""
        names = [
            "odometry", "wheels", "motor_state", "markers", "pose", "control_pose", "pose_history", "initial_pose", "window",
            "confidence", "classify", "steering", "controller_diag", "mission", "mission_cancel", "obstacles", "scan",
            "record_snapshot", "sim_person", "sim_pedestrians", "sim_event",
        ]  # fmt: skip
        return {n: getattr(self, n) for n in names}


def keys_for(robot_id: str | None = None) -> Keys:
    if robot_id is None:
        from shared.settings import get_settings

        robot_id = get_settings().bus.robot_id
    return Keys(robot_id)
