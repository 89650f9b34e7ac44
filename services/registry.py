"""The single definition of humanav's processes.

``humanav up``, the test harness, the demo and ``compose.yaml`` all use :data:`SERVICES`
(compose.yaml is generated from it by ``humanav compose`` and a test checks they agree).
Order = start order (the motor bridge first, so odometry exists; the API last). A service with a
``profile`` (the recorder) is optional: ``humanav up`` starts it only when asked (``--record``), first,
the demo and the benchmarks never do, and compose puts it in that compose profile
(``docker compose --profile record up``).
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class ServiceSpec:
    name: str
    target: str  # "package.module:Class"
    description: str
    ready_timeout_s: float = 30.0
    ports: tuple[str, ...] = ()
    env: dict[str, str] = field(default_factory=dict)
    # what the service reads from the bus: (attribute of shared.bus.keys.Keys, shared.bus.messages model name);
    # "heartbeat:controller" = Keys.heartbeat("controller"), "status:*" = any Keys.status(<name>);
    # the "classify" key is a queryable. Used by the fuzzer (services/reliability.py). The perception entry lists
    # what its default source (perception.source = sim) reads; the scan source reads scan and pose.
    subscribes: tuple[tuple[str, str], ...] = ()
    # optional service: the compose profile it belongs to (None = always started)
    profile: str | None = None

    @property
    def module(self) -> str:
        return self.target.partition(":")[0]


SERVICES: tuple[ServiceSpec, ...] = (
    ServiceSpec("motor-bridge", "services.motor_bridge:MotorBridge",
                "actuators: steering torque in, odometry and wheel state out",
                subscribes=(("steering", "SteeringCommand"), ("heartbeat:controller", "Heartbeat"))),
    ServiceSpec("localiser", "services.localiser:Localiser", "EKF: odometry + floor markers (+ initial pose) → pose",
                subscribes=(("odometry", "Odometry"), ("markers", "MarkerObservation"), ("initial_pose", "InitialPose"))),
    ServiceSpec("reconstructor", "services.reconstructor:Reconstructor", "pose stream → live path window (5×n)",
                subscribes=(("pose", "Pose"), ("mission", "Mission"), ("mission_cancel", "MissionCancel"))),
    ServiceSpec("classifier", "services.classifier:ClassifierService", "window → confidences (ε_L, ε_R, ε_S) and latent z",
                subscribes=(("window", "PathWindow"), ("classify", "ClassifyRequest"))),
    ServiceSpec("perception", "services.perception:Perception", "people around the walker → tracked obstacles",
                subscribes=(("sim_pedestrians", "SimPedestrians"), ("sim_person", "PersonState"), ("pose", "Pose"))),
    ServiceSpec("controller", "services.controller:Controller", "behavioural guidance law → steering torque",
                subscribes=(("control_pose", "Pose"), ("pose", "Pose"), ("wheels", "WheelState"), ("confidence", "Confidence"),
                            ("mission", "Mission"), ("mission_cancel", "MissionCancel"), ("obstacles", "DynamicObstacle"))),
    ServiceSpec("api", "services.api.service:ApiService", "HTTP API and web page: destinations, maps, status",
                ports=("8000:8000",),
                subscribes=(("pose", "Pose"), ("controller_diag", "ControllerDiagnostics"), ("motor_state", "MotorState"),
                            ("confidence", "Confidence"), ("status:*", "ServiceStatus"))),
    ServiceSpec("recorder", "services.recorder:Recorder", "bus recorder: every sample to rolling MCAP files, incident snapshots",
                profile="record"),
)  # fmt: skip

#: the services started unless asked otherwise (``humanav up``, the demo, the benchmarks)
DEFAULT_SERVICES: tuple[ServiceSpec, ...] = tuple(s for s in SERVICES if s.profile is None)

BY_NAME = {s.name: s for s in SERVICES}


class UnknownService(KeyError):
    def __str__(self) -> str:
        return f"unknown service {self.args[0]!r}; known: {', '.join(BY_NAME)}"


def get(name: str) -> ServiceSpec:
    try:
        return BY_NAME[name]
    except KeyError:
        raise UnknownService(name) from None
