"""controller: behavioural guidance (or the baseline) → steering torque commands.

Inputs: ``pose`` (localiser), ``wheels`` (motor bridge), ``confidence`` (classifier),
``mission`` / ``mission/cancel`` (API), ``obstacles``. Output: ``steering`` (SteeringCommand)
and ``controller/diag`` (ControllerDiagnostics), computed on every pose
(``controller.trigger = pose``, lowest latency) or at ``controller.rate_hz`` (``timer``).

Modes: ``idle`` (no mission, or goal reached: zero torque), ``guiding``, ``disengaged``
(the person opposed strongly for ``opposition_time_s``: zero torque for ``disengage_s``,
never inside a danger zone), ``degraded`` (no fresh confidence for
``confidence_timeout_s``: the ``safe_behaviour`` — zero torque, or guidance with λ = 1 —
never a stale λ; or no fresh pose / wheel state: zero torque).
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

import numpy as np

from services.base import Service
from shared.guidance.control_law import BaselineGains, ErrorDifferentiator, Gains, baseline_torque, behavioural_torque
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
from shared.guidance.mission_geometry import MissionGeometry
from shared.sim.walker_model import wrap


@dataclass
class _Blend:
    start: float
    torque: tuple[float, float]


class Controller(Service):
    name = "controller"

    def __init__(self, ctx) -> None:  # type: ignore[no-untyped-def]
        super().__init__(ctx)
        c = self.settings.controller
        self.tick_hz_value = c.rate_hz if c.trigger == "timer" else 5.0
        self._lock = threading.RLock()
        self.gains = Gains.from_settings(c)
        self.bgains = BaselineGains(k0=c.baseline_k0, k1=c.baseline_k1, d0=c.baseline_d0, d1=c.baseline_d1)
        self.geo: MissionGeometry | None = None
        self.mission: Mission | None = None
        self.pose: Pose | None = None
        self.pose_rx = -math.inf
        self.wheels: WheelState | None = None
        self.wheels_rx = -math.inf
        self.conf: Confidence | None = None
        self.conf_rx = -math.inf
        self.diff = ErrorDifferentiator()
        self.bdiff = ErrorDifferentiator()
        self.last_ref_key: tuple[int, int, str] | None = None  # the reference (cell) the law last used
        self.oppose_s = 0.0
        self.disengaged_until = -math.inf
        self.last_t: float | None = None
        self.last_torque = (0.0, 0.0)
        self.blend: _Blend | None = None
        self.obstacles: dict[str, tuple[DynamicObstacle, float]] = {}
        self.seq = 0
        self.mode = "idle"
        self.goal_reached = False

    def period(self) -> float:
        return 1.0 / self.tick_hz_value

    # ------------------------------------------------------------------ inputs
    def setup(self) -> None:
        k = self.keys
        self.pub_cmd = self.bus.publisher(k.steering, SteeringCommand)
        self.pub_diag = self.bus.publisher(k.controller_diag, ControllerDiagnostics)
        self.bus.subscribe(k.pose, Pose, self.on_pose)
        self.bus.subscribe(k.wheels, WheelState, self.on_wheels)
        self.bus.subscribe(k.confidence, Confidence, self.on_confidence)
        self.bus.subscribe(k.mission, Mission, self.on_mission)
        self.bus.subscribe(k.mission_cancel, MissionCancel, self.on_cancel)
        self.bus.subscribe(k.obstacles, DynamicObstacle, self.on_obstacle)

    def on_mission(self, m: Mission) -> None:
        if self.mission is not None and m.mission_id == self.mission.mission_id and m == self.mission:
            self.counters.inc("mission.duplicate")  # e.g. re-sent for a restarted service: keep state
            return
        try:
            geo = MissionGeometry(m)
        except ValueError as exc:
            self.counters.inc("rejected.mission.geometry")
            self.log.warning("mission %s rejected: %s", m.mission_id, exc)
            return
        with self._lock:
            if self.mission is not None and self.mode == "guiding":
                self.blend = _Blend(time.monotonic(), self.last_torque)  # goal change: no torque jump
            self.mission, self.geo = m, geo
            self.goal_reached = False
            self.disengaged_until = -math.inf
            self.oppose_s = 0.0
            for oid, (ob, _exp) in self.obstacles.items():
                geo.add_obstacle(oid, ob.x_m, ob.y_m, ob.radius_m, self.settings.controller.obstacle_margin_m)
        self.log.info("mission %s: %d cells, goal (%.2f, %.2f)", m.mission_id, len(m.cells), m.goal_x_m, m.goal_y_m)

    def on_cancel(self, m: MissionCancel) -> None:
        with self._lock:
            if self.mission is not None and (m.mission_id == self.mission.mission_id or m.mission_id == "*"):
                self.mission, self.geo, self.blend = None, None, None
                self.log.info("mission %s cancelled", m.mission_id)

    def on_obstacle(self, o: DynamicObstacle) -> None:
        with self._lock:
            self.obstacles[o.obstacle_id] = (o, time.monotonic() + o.ttl_s)
            if self.geo is not None:
                self.geo.add_obstacle(o.obstacle_id, o.x_m, o.y_m, o.radius_m, self.settings.controller.obstacle_margin_m)

    def on_wheels(self, w: WheelState) -> None:
        self.wheels, self.wheels_rx = w, time.monotonic()

    def on_confidence(self, c: Confidence) -> None:
        now = time.time()
        age = now - c.stamp_s
        if c.odom_stamp_s > 0:  # the confidence is as old as the odometry that completed its window
            age = max(age, now - c.odom_stamp_s)
        if age > self.settings.controller.confidence_timeout_s:
            self.counters.inc("stale.confidence")
            return
        self.conf, self.conf_rx = c, time.monotonic()

    def on_pose(self, p: Pose) -> None:
        if time.time() - p.stamp_s > self.settings.controller.pose_timeout_s:
            self.counters.inc("stale.pose")  # e.g. a backlog after SIGSTOP/SIGCONT: never act on it
            return
        self.pose, self.pose_rx = p, time.monotonic()
        if self.settings.controller.trigger == "pose":
            self.step(self.pose_rx)

    def tick(self, now: float) -> None:
        if self.settings.controller.trigger == "timer":
            self.step(now)
        else:  # trigger=pose: still publish an idle/degraded command when poses stop
            if now - self.pose_rx > self.settings.controller.pose_timeout_s:
                self.step(now)
        self._expire_obstacles(now)

    def _expire_obstacles(self, now: float) -> None:
        with self._lock:
            for oid in [k for k, (_o, exp) in self.obstacles.items() if exp < now]:
                self.obstacles.pop(oid)
                if self.geo is not None:
                    self.geo.remove_obstacle(oid)

    # ------------------------------------------------------------------ law
    def step(self, now: float) -> None:
        with self._lock:  # the pose callback and the tick may both step: keep seq and order strict
            self._step(now)

    def _step(self, now: float) -> None:
        tl, tr, diag = self._compute(now)
        self.last_torque = (tl, tr)
        rid = self.keys.robot_id
        pose = self.pose
        seq = self.seq
        self.seq += 1
        self.pub_cmd.put(
            SteeringCommand(robot_id=rid, seq=seq, torque_left_nm=tl, torque_right_nm=tr, mode=diag["mode"],
                            mission_id=self.mission.mission_id if self.mission else None,
                            odom_seq=pose.odom_seq if pose else -1, odom_stamp_s=pose.odom_stamp_s if pose else 0.0)
        )  # fmt: skip
        self.pub_diag.put(ControllerDiagnostics(robot_id=rid, seq=seq, torque_left_nm=tl, torque_right_nm=tr, **diag))
        self.mode = diag["mode"]
        self.counters.inc(f"mode.{diag['mode']}")

    def _compute(self, now: float) -> tuple[float, float, dict]:
        c = self.settings.controller
        w = self.settings.walker
        diag: dict = {"mode": "idle", "mission_id": self.mission.mission_id if self.mission else None}
        pose, wheels, geo = self.pose, self.wheels, self.geo
        if pose is not None:
            diag.update(x_m=pose.x_m, y_m=pose.y_m, theta_rad=pose.theta_rad)
        if geo is None or self.mission is None:
            self.diff.reset()
            return 0.0, 0.0, {**diag, "reason": "no mission"}
        if pose is None or now - self.pose_rx > c.pose_timeout_s or wheels is None or now - self.wheels_rx > c.pose_timeout_s:
            self.diff.reset()
            return 0.0, 0.0, {**diag, "mode": "degraded", "reason": "no fresh pose or wheel state"}
        x, y, th, v = pose.x_m, pose.y_m, pose.theta_rad, pose.v_mps
        if self.goal_reached or geo.goal_distance(x, y) < self.mission.goal_tolerance_m:
            self.goal_reached = True
            return 0.0, 0.0, {**diag, "reason": "goal reached"}
        ref = geo.reference(x, y, th)
        in_danger = geo.in_danger_zone(x, y)
        diag.update(cell_ix=ref.ix, cell_iy=ref.iy, ref_class=ref.cls, theta_ref_rad=wrap(ref.theta),
                    kappa_ref_1pm=max(-100.0, min(100.0, ref.kappa)), deviation_m=ref.deviation, in_danger_zone=in_danger)  # fmt: skip
        # ---- exceptions: disengagement after strong opposition (never in a danger zone)
        dt = 0.0 if self.last_t is None else max(0.0, min(0.2, now - self.last_t))
        self.last_t = now
        if now < self.disengaged_until and not in_danger:
            self.diff.reset()
            return 0.0, 0.0, {**diag, "mode": "disengaged", "reason": "person opposed guidance"}
        opposing = False
        el, er = wheels.effort_left_nm, wheels.effort_right_nm
        if el is not None and er is not None:
            tl0, tr0 = self.last_torque
            for e, t in ((el, tl0), (er, tr0)):
                if e * t < 0 and abs(e) > c.opposition_effort_nm:
                    opposing = True
        self.oppose_s = self.oppose_s + dt if opposing else 0.0
        if self.oppose_s >= c.opposition_time_s and not in_danger:
            self.disengaged_until = now + c.disengage_s
            self.oppose_s = 0.0
            self.counters.inc("disengagements")
            self.diff.reset()
            return 0.0, 0.0, {**diag, "mode": "disengaged", "reason": "person opposed guidance"}
        # ---- confidence (never stale)
        conf_fresh = self.conf is not None and now - self.conf_rx <= c.confidence_timeout_s
        mode = "guiding"
        if conf_fresh:
            assert self.conf is not None
            eps = sum(self.conf.p(k) for k in self._window_classes(ref))
        elif c.law == "baseline":  # the baseline does not use the classifier
            eps = 0.0
        elif c.safe_behaviour == "max_lambda":
            eps, mode = 0.0, "degraded"
        else:
            self.diff.reset()
            return 0.0, 0.0, {**diag, "mode": "degraded", "reason": "no fresh confidence"}
        lim = c.torque_limit_nm
        if c.law == "baseline":
            look = geo.lookahead_heading(x, y, self.bgains.lookahead_m)
            tl, tr, e_l, e_r = baseline_torque(theta=th, alpha_left=wheels.alpha_left_rad, alpha_right=wheels.alpha_right_rad,
                                               heading_to_path=look, deviation=ref.deviation, gains=self.bgains,
                                               diff=self.bdiff, t=now, limit=lim)  # fmt: skip
            diag.update(epsilon=eps, e_beta_left_rad=e_l, e_beta_right_rad=e_r, reason="baseline")
            diag["lambda"] = 1.0
        else:
            key = (ref.ix, ref.iy, ref.source)
            law = behavioural_torque(theta=th, v=v, alpha_left=wheels.alpha_left_rad, alpha_right=wheels.alpha_right_rad,
                                     theta_ref=ref.theta, kappa_ref=ref.kappa, epsilon=eps, gains=self.gains,
                                     wheelbase=w.wheelbase_m, track=w.track_m, diff=self.diff, t=now, limit=lim,
                                     reference_changed=key != self.last_ref_key)  # fmt: skip
            self.last_ref_key = key
            tl, tr = law.torque_left, law.torque_right
            diag.update(epsilon=eps, e_alpha_left_rad=law.e_alpha_left, e_alpha_right_rad=law.e_alpha_right,
                        e_beta_left_rad=law.e_beta_left, e_beta_right_rad=law.e_beta_right)  # fmt: skip
            diag["lambda"] = law.lam
        if self.blend is not None:  # goal change: blend from the last torque, no jump
            k = (now - self.blend.start) / c.goal_blend_s if c.goal_blend_s > 0 else 1.0
            if k >= 1.0:
                self.blend = None
            else:
                tl = (1 - k) * self.blend.torque[0] + k * tl
                tr = (1 - k) * self.blend.torque[1] + k * tr
        if not (math.isfinite(tl) and math.isfinite(tr)):
            return 0.0, 0.0, {**diag, "mode": "degraded", "reason": "non-finite torque"}
        return float(np.clip(tl, -lim, lim)), float(np.clip(tr, -lim, lim)), {**diag, "mode": mode}

    def _window_classes(self, ref) -> tuple[str, ...]:  # type: ignore[no-untyped-def]
        """The reference class(es) the classified window is compared with; ε = Σ p(c) over them.

        The behavioural map assigns a window to the cell of its last sample, so with
        ``epsilon_cell = window`` (default) the reference is that of the cell where the classified
        window ended (it trails the walker by about half the smoothing span); ``walker`` = the
        walker's cell. With ``ambiguous_band`` a reference whose own turn over a window,
        Δθ* = κ*·(n−1)·δs, lies in the geometric labels' ambiguous band (between
        ``windows.straight_threshold_rad`` and ``windows.turn_threshold_rad``) accepts both the
        turn and straight: such a window is neither class by the labels' own definition. With
        ``accept_modes`` (default) the classes are those of the cell's goal-directed behaviour
        modes (the mission's ``CellReference.accepted``) whose heading is within
        ``bmap.accept_tolerance_rad`` of the walker's: straight on is accepted where people walk
        straight towards the goal, not where they walk straight somewhere else."""
        c = self.settings.controller
        wref = ref
        if c.epsilon_cell == "window" and self.conf is not None and self.geo is not None:
            wref = self.geo.reference(self.conf.x_m, self.conf.y_m, ref.theta)
        if c.accept_modes:
            heading = self.pose.theta_rad if self.pose is not None else ref.theta
            out = wref.accepted_classes(heading, self.settings.bmap.accept_tolerance_rad)
        else:
            out = {wref.cls}
        if not c.ambiguous_band:
            return tuple(sorted(out))
        w = self.settings.windows
        dth = wref.kappa * (w.n - 1) * w.ds_m
        if abs(dth) < w.turn_threshold_rad:
            out.add("straight")
        if dth > w.straight_threshold_rad:
            out.add("left")
        if dth < -w.straight_threshold_rad:
            out.add("right")
        return tuple(sorted(out))

    def info(self) -> dict[str, str]:
        return {"mode": self.mode, "mission": self.mission.mission_id if self.mission else "", "law": self.settings.controller.law}
