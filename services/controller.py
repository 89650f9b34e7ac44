"""controller: the guidance state machine (:class:`shared.guidance.guidance.Guidance`) on the bus.

Inputs: ``pose/control`` (the localiser's first copy of each pose; its later copy on ``pose`` is skipped,
a newer pose there is taken), ``wheels`` (motor bridge), ``confidence`` (classifier),
``mission`` / ``mission/cancel`` (API), ``obstacles`` (perception; stale ones rejected, the others
kept or refused by the guidance, every outcome counted). Output: ``steering`` (SteeringCommand)
and ``controller/diag`` (ControllerDiagnostics), computed on every pose
(``controller.trigger = pose``, lowest latency) or at ``controller.rate_hz`` (``timer``).
This process only keeps the latest inputs with their receive times, drops stale ones (counted),
steps the guidance and publishes; the modes and laws are the guidance's (see its module). The floor
map ``maps.active`` is loaded once: detours are checked against its walls for missions on it.
"""

from __future__ import annotations

import threading
import time

from services.base import Service
from shared.bus.messages import (
    Confidence,
    ControllerDiagnostics,
    DynamicObstacle,
    Mission,
    MissionCancel,
    Pose,
    SteeringCommand,
    WheelState,
)
from shared.guidance.guidance import Guidance, GuidanceInputs, MissionRejected


class Controller(Service):
    name = "controller"

    def __init__(self, ctx) -> None:  # type: ignore[no-untyped-def]
        super().__init__(ctx)
        c = self.settings.controller
        self.tick_hz_value = c.rate_hz if c.trigger == "timer" else 5.0
        self._lock = threading.RLock()
        self.guidance = Guidance(self.settings, fmap=self._load_map())
        self.inputs = GuidanceInputs()
        self.seq = 0
        self._last_pose: Pose | None = None  # the last pose taken (from pose/control, or a newer one from pose)

    def period(self) -> float:
        return 1.0 / self.tick_hz_value

    def _load_map(self):  # type: ignore[no-untyped-def]
        from shared.maps.loading import load_map

        try:
            return load_map(self.settings.maps.active)
        except Exception as exc:  # noqa: BLE001 - without a map no detour is known to be safe (the guidance says so)
            self.log.warning("no floor map %r (%s): detours cannot be checked against walls", self.settings.maps.active, exc)
            return None

    @property
    def mode(self) -> str:
        return self.guidance.state.mode

    # ------------------------------------------------------------------ inputs
    def setup(self) -> None:
        k = self.keys
        self.pub_cmd = self.bus.publisher(k.steering, SteeringCommand)
        self.pub_diag = self.bus.publisher(k.controller_diag, ControllerDiagnostics)
        self.bus.subscribe(k.control_pose, Pose, self.on_pose)
        self.bus.subscribe(k.pose, Pose, self.on_public_pose)
        self.bus.subscribe(k.wheels, WheelState, self.on_wheels)
        self.bus.subscribe(k.confidence, Confidence, self.on_confidence)
        self.bus.subscribe(k.mission, Mission, self.on_mission)
        self.bus.subscribe(k.mission_cancel, MissionCancel, self.on_cancel)
        self.bus.subscribe(k.obstacles, DynamicObstacle, self.on_obstacle)

    def on_mission(self, m: Mission) -> None:
        with self._lock:
            try:
                new = self.guidance.set_mission(m, time.monotonic())
            except MissionRejected as exc:
                self.counters.inc("rejected.mission.geometry")
                self.log.warning("mission %s rejected: %s", m.mission_id, exc)
                return
        if not new:
            self.counters.inc("mission.duplicate")  # e.g. re-sent for a restarted service: keep state
            return
        self.log.info("mission %s: %d cells, goal (%.2f, %.2f)", m.mission_id, len(m.cells), m.goal_x_m, m.goal_y_m)

    def on_cancel(self, m: MissionCancel) -> None:
        with self._lock:
            if self.guidance.cancel(m.mission_id):
                self.log.info("mission %s cancelled", m.mission_id)

    def on_obstacle(self, o: DynamicObstacle) -> None:
        age = time.time() - o.stamp_s
        if age > self.settings.controller.obstacle_max_age_s:
            self.counters.inc("rejected.obstacles.stale")
            return
        if age < -1.0:
            self.counters.inc("rejected.obstacles.future")
            return
        with self._lock:
            outcome = self.guidance.set_obstacle(o, time.monotonic() - max(0.0, age))
        rejected = outcome.startswith("rejected")
        self.counters.inc(outcome.replace("rejected.", "rejected.obstacles.") if rejected else f"obstacles.{outcome}")

    def _update(self, **kw: object) -> None:
        # twice every 10 ms: the snapshot built from its fields (dataclasses.replace costs ~1.5 × as much)
        with self._lock:
            self.inputs = GuidanceInputs(**{**self.inputs.__dict__, **kw})  # type: ignore[arg-type]

    def on_wheels(self, w: WheelState) -> None:
        self._update(wheels=w, wheels_t=time.monotonic())

    def on_confidence(self, c: Confidence) -> None:
        now = time.time()
        age = now - c.stamp_s
        if c.odom_stamp_s > 0:  # the confidence is as old as the odometry that completed its window
            age = max(age, now - c.odom_stamp_s)
        if age > self.settings.controller.confidence_timeout_s:
            self.counters.inc("stale.confidence")
            return
        self._update(confidence=c, confidence_t=time.monotonic())

    def on_public_pose(self, p: Pose) -> None:
        """A pose on ``pose`` no newer than the last one taken — the localiser's later copy of the one taken from
        ``pose/control`` — is skipped (counted ``pose.copies``); a newer one (from a tool or localiser that publishes
        only ``pose``) is taken like any other."""
        last = self._last_pose
        if last is not None and p.stamp_s <= last.stamp_s:
            self.counters.inc("pose.copies")
            return
        self.on_pose(p)

    def on_pose(self, p: Pose) -> None:
        if time.time() - p.stamp_s > self.settings.controller.pose_timeout_s:
            self.counters.inc("stale.pose")  # e.g. a backlog after SIGSTOP/SIGCONT: never act on it
            return
        t = time.monotonic()
        with self._lock:  # an RLock: _update takes it again
            self._last_pose = p
            self._update(pose=p, pose_t=t)
        if self.settings.controller.trigger == "pose":
            self.step(t)

    def tick(self, now: float) -> None:
        if self.settings.controller.trigger == "timer":
            self.step(now)
        elif now - self.inputs.pose_t > self.settings.controller.pose_timeout_s:
            self.step(now)  # trigger=pose: still publish an idle/degraded command when poses stop
        with self._lock:
            self.guidance.expire_obstacles(now)

    # ------------------------------------------------------------------ step and publish
    def step(self, now: float) -> None:
        with self._lock:  # the pose callback and the tick may both step: keep seq and order strict
            out = self.guidance.step(self.inputs, now)
            pose = self.inputs.pose
            rid = self.keys.robot_id
            seq = self.seq
            self.seq += 1
            mission_id = self.guidance.mission.mission_id if self.guidance.mission else None
            self.pub_cmd.put(
                SteeringCommand(robot_id=rid, seq=seq, torque_left_nm=out.torque_left, torque_right_nm=out.torque_right,
                                mode=out.mode, mission_id=mission_id, odom_seq=pose.odom_seq if pose else -1,
                                odom_stamp_s=pose.odom_stamp_s if pose else 0.0)
            )  # fmt: skip
            self.pub_diag.put(ControllerDiagnostics(robot_id=rid, seq=seq, torque_left_nm=out.torque_left,
                                                    torque_right_nm=out.torque_right, **out.diag))  # fmt: skip
        self.counters.inc(f"mode.{out.mode}")
        if "disengaged" in out.events:
            self.counters.inc("disengagements")

    def info(self) -> dict[str, str]:
        m = self.guidance.mission
        walls = self.guidance.geo is not None and self.guidance.geo.walls is not None
        return {"mode": self.mode, "mission": m.mission_id if m else "", "law": self.guidance.law,
                "obstacles": str(len(self.guidance.state.obstacles)), "detour_walls": "checked" if walls else "no map"}

