"""The guidance state machine: the paper's online guidance as a plain object (no bus, no clock).

``Guidance.step(inputs, now)`` turns the latest pose, wheel state and confidence (each with the
time it was received, on the same clock as ``now``) into a steering command and its diagnostics.
The controller service is a thin shell around it (subscriptions, timers, publishing); the
in-process demo, ``humanav assess`` and the tests drive the very same object.

Modes (``GuidanceOutput.mode``):

- ``idle`` — no mission, or the goal is reached: zero torque.
- ``guiding`` — the law's torque: λ = 1 − ε (behavioural), or the baselines.
- ``disengaged`` — the person opposed the command with more than ``opposition_effort_nm`` for
  ``opposition_time_s``: zero torque for ``disengage_s`` — never inside a danger zone.
- ``degraded`` — no fresh pose or wheel state (``pose_timeout_s``): zero torque; no fresh
  confidence (``confidence_timeout_s``) for a law that needs it: ``safe_behaviour`` (zero torque,
  or guidance with λ = 1 — never a stale λ); a non-finite torque: zero.
- ``blocked`` — an obstacle is in the way, no safe detour exists (see below) and the walker would
  reach it within ``detour_block_s`` (going on at its speed): zero torque and the reason; the person,
  who sees the obstacle, is left in charge (farther away guidance goes on, the reason says so; inside a
  danger zone guidance goes on along the route).

Laws (``controller.law``):

- ``behavioural`` — the paper's visco-elastic law (:func:`~shared.guidance.control_law.behavioural_torque`)
  towards the behavioural map's reference of the walker's cell (c*, θ*, κ*), λ = 1 − ε with ε from
  :mod:`shared.guidance.confidence`.
- ``fixed-lambda`` — the same law and gains with λ ≡ 1 and the route's own heading and curvature at
  the walker's projection as the reference: the law without the behavioural map (a fair rival).
- ``baseline`` — Andreetto et al. 2019: path following with stiffness and damping growing with the
  deviation from the route (:func:`~shared.guidance.control_law.baseline_torque`).
- ``unguided`` — no torque ever (mode ``idle``, reason "guidance off"): the walker as a plain rollator, the
  comparator that shows what the person does alone.

A goal change blends from the last torque over ``goal_blend_s`` (no torque jump).

Dynamic obstacles (:meth:`Guidance.set_obstacle`, from the perception service): non-finite ones never
decode; one farther than ``obstacle_max_range_m`` from the walker is rejected, beyond
``max_obstacles`` the farthest is dropped, ``ttl_s`` is capped to ``obstacle_max_ttl_s`` — each
outcome is returned for the caller to count. While obstacles are kept the step replans (at most every
``detour_replan_s``) a detour around those in the way (:mod:`shared.guidance.detour`: a G2 clothoid
clear of the obstacles' predicted positions and of the walls of the mission's map, ``fmap``); the
reference follows the detour, ε is still taken against the behavioural map's cell. The diagnostics
carry ``obstacles``, ``detour_id`` and ``obstacle_distance_m``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from shared.bus.messages import Confidence, DynamicObstacle, Mission, Pose, WheelState
from shared.common.angles import wrap
from shared.guidance.confidence import EpsilonRule, accepted_classes, epsilon
from shared.guidance.control_law import (
    BaselineGains,
    ErrorDifferentiator,
    Gains,
    baseline_targets,
    baseline_torque,
    behavioural_torque,
)
from shared.guidance.detour import DetourParams, DetourPlan, ObstacleTrack, WallCheck
from shared.guidance.mission_geometry import MissionGeometry, Reference

LAWS = ("behavioural", "baseline", "fixed-lambda", "unguided")
MODES = ("idle", "guiding", "disengaged", "degraded", "blocked")


class MissionRejected(ValueError):
    """A mission whose geometry cannot be used (e.g. a route of fewer than 2 points)."""


@dataclass(frozen=True)
class GuidanceInputs:
    """The latest inputs and the time each was received (same clock as ``now`` in :meth:`Guidance.step`)."""

    pose: Pose | None = None
    pose_t: float = -math.inf
    wheels: WheelState | None = None
    wheels_t: float = -math.inf
    confidence: Confidence | None = None
    confidence_t: float = -math.inf


@dataclass(frozen=True)
class GuidanceOutput:
    torque_left: float
    torque_right: float
    mode: str
    diag: dict[str, Any]  # the ControllerDiagnostics fields (without robot_id, seq and torques)
    events: tuple[str, ...] = ()  # "disengaged" when guidance disengaged at this step

    @property
    def lam(self) -> float:
        return float(self.diag.get("lambda", 0.0))

    @property
    def eps(self) -> float:
        return float(self.diag.get("epsilon", 0.0))


@dataclass
class Blend:
    start: float
    torque: tuple[float, float]


@dataclass
class GuidanceState:
    """Everything the state machine remembers between steps (explicit, inspectable)."""

    mode: str = "idle"
    goal_reached: bool = False
    oppose_s: float = 0.0
    disengaged_until: float = -math.inf
    last_t: float | None = None
    last_torque: tuple[float, float] = (0.0, 0.0)
    blend: Blend | None = None
    last_ref_key: tuple[Any, ...] | None = None
    disengagements: int = 0
    obstacles: dict[str, tuple[DynamicObstacle, float]] = field(default_factory=dict)  # id → (obstacle, expiry)
    obstacle_t: dict[str, float] = field(default_factory=dict)  # id → when it was last set
    plan: DetourPlan | None = None
    plan_t: float = -math.inf
    last_xy: tuple[float, float] | None = None  # the walker's position at the last step (obstacle range check)


class Guidance:
    """The online guidance for one walker (see module docstring).

    ``settings`` is a :class:`shared.settings.Settings`; ``law`` overrides ``settings.controller.law``;
    ``fmap`` is the floor map the walker is on (detours are checked against its walls when a mission's
    ``map_hash`` is its content hash; otherwise no detour is known to be safe).
    """

    def __init__(self, settings: Any, *, law: str | None = None, fmap: Any = None) -> None:
        c = settings.controller
        self.settings = settings
        self.law = law or c.law
        if self.law not in LAWS:
            raise ValueError(f"unknown guidance law {self.law!r}; known: {', '.join(LAWS)}")
        self.gains = Gains.from_settings(c)
        self.bgains = BaselineGains(k0=c.baseline_k0, k1=c.baseline_k1, d0=c.baseline_d0, d1=c.baseline_d1,
                                    turnaround_band_rad=c.turnaround_band_rad)
        self.rule = EpsilonRule.from_settings(settings)
        self.mission: Mission | None = None
        self.geo: MissionGeometry | None = None
        self.state = GuidanceState()
        self.diff = ErrorDifferentiator()
        self.bdiff = ErrorDifferentiator()
        self.walls: WallCheck | None = WallCheck(fmap) if fmap is not None else None
        self.detour_params = DetourParams.from_settings(settings)
        # (confidence, geometry, its detours, the window's reference): a confidence is taken for many steps
        self._wref: tuple[Confidence, MissionGeometry, Any, Reference] | None = None

    # ------------------------------------------------------------------ mission and obstacles
    def set_mission(self, m: Mission, now: float) -> bool:
        """Take a new mission; False if it is the one in force (a re-send keeps the state).
        Raises :class:`MissionRejected` if its geometry is unusable."""
        if self.mission is not None and m.mission_id == self.mission.mission_id and m == self.mission:
            return False
        walls = self.walls if self.walls is not None and self.walls.map_hash == m.map_hash else None
        try:
            geo = MissionGeometry(m, walls, self.detour_params)
        except ValueError as exc:
            raise MissionRejected(str(exc)) from exc
        st = self.state
        if self.mission is not None and st.mode == "guiding":
            st.blend = Blend(now, st.last_torque)  # goal change: no torque jump
        self.mission, self.geo = m, geo
        st.goal_reached = False
        st.disengaged_until = -math.inf
        st.oppose_s = 0.0
        st.plan = None
        return True

    def cancel(self, mission_id: str) -> bool:
        """Cancel the mission in force if its id matches (``"*"`` = any). True if one was cancelled."""
        if self.mission is None or (mission_id != self.mission.mission_id and mission_id != "*"):
            return False
        self.mission, self.geo, self.state.blend = None, None, None
        return True

    def set_obstacle(self, o: DynamicObstacle, now: float) -> str:
        """Keep (or update) an obstacle until ``now + ttl_s``. Returns the outcome for the caller to count:
        ``accepted``, ``rejected.far`` (farther than ``obstacle_max_range_m`` from the walker, or from the
        route before any pose), ``rejected.cap`` (``max_obstacles`` kept, all nearer) or ``evicted``
        (accepted, the farthest kept one dropped)."""
        c = self.settings.controller
        st = self.state
        d = self._obstacle_distance(o)
        if not math.isfinite(d) or d > c.obstacle_max_range_m:
            return "rejected.far"
        outcome = "accepted"
        if o.obstacle_id not in st.obstacles and len(st.obstacles) >= c.max_obstacles:
            far_id, far_d = max(((k, self._obstacle_distance(v[0])) for k, v in st.obstacles.items()), key=lambda kv: kv[1])
            if far_d <= d:
                return "rejected.cap"
            st.obstacles.pop(far_id)
            st.obstacle_t.pop(far_id, None)
            outcome = "evicted"
        st.obstacles[o.obstacle_id] = (o, now + min(o.ttl_s, c.obstacle_max_ttl_s))
        st.obstacle_t[o.obstacle_id] = now
        return outcome

    def _obstacle_distance(self, o: DynamicObstacle) -> float:
        st = self.state
        if st.last_xy is not None:
            return math.hypot(o.x_m - st.last_xy[0], o.y_m - st.last_xy[1])
        if self.geo is not None:
            return self.geo.nearest(o.x_m, o.y_m)[1]
        return 0.0  # no pose and no mission yet: kept (it expires with its ttl)

    def expire_obstacles(self, now: float) -> list[str]:
        gone = [k for k, (_o, exp) in self.state.obstacles.items() if exp < now]
        for oid in gone:
            self.state.obstacles.pop(oid)
            self.state.obstacle_t.pop(oid, None)
        return gone

    def _update_detour(self, x: float, y: float, v: float, now: float) -> DetourPlan | None:
        """Replan the detour every ``detour_replan_s`` while obstacles are kept; None = no obstacle."""
        st, geo = self.state, self.geo
        assert geo is not None
        self.expire_obstacles(now)
        if not st.obstacles:
            if geo.detours or st.plan is not None:
                geo.clear_detour()
                st.plan = None
            return None
        # replanned as the obstacles change and the walker moves on, at most every detour_replan_s
        if st.plan is None or now - st.plan_t >= self.settings.controller.detour_replan_s:
            tracks = []
            for k, (o, _e) in st.obstacles.items():
                age = max(0.0, min(1.0, now - st.obstacle_t.get(k, now)))  # it moved on since its message
                tracks.append(ObstacleTrack(k, o.x_m + o.vx_mps * age, o.y_m + o.vy_mps * age, o.vx_mps, o.vy_mps, o.radius_m))
            plan = geo.plan_detour(x, y, v, tracks)
            was_blocked = st.plan is not None and st.plan.status == "blocked" and not st.plan.reason.startswith("confirming")
            if plan.status == "detour" and was_blocked:
                # out of "no safe detour": steer only once a second plan in a row finds one (no torque flicker)
                plan = DetourPlan("blocked", plan.detour, f"confirming the {plan.reason}", plan.conflicts)
            st.plan = plan
            st.plan_t = now
        return st.plan

    # ------------------------------------------------------------------ the step
    def step(self, inputs: GuidanceInputs, now: float) -> GuidanceOutput:
        tl, tr, diag, events = self._compute(inputs, now)
        self.state.last_torque = (tl, tr)
        self.state.mode = diag["mode"]
        if "disengaged" in events:
            self.state.disengagements += 1
        return GuidanceOutput(tl, tr, diag["mode"], diag, events)

    def _zero(self, diag: dict[str, Any], mode: str, reason: str, events: tuple[str, ...] = ()) -> tuple:
        self.diff.reset()
        return 0.0, 0.0, {**diag, "mode": mode, "reason": reason}, events

    def _compute(self, inp: GuidanceInputs, now: float) -> tuple[float, float, dict[str, Any], tuple[str, ...]]:
        c = self.settings.controller
        st = self.state
        diag: dict[str, Any] = {"mode": "idle", "mission_id": self.mission.mission_id if self.mission else None}
        pose, wheels, geo = inp.pose, inp.wheels, self.geo
        if pose is not None:
            diag.update(x_m=pose.x_m, y_m=pose.y_m, theta_rad=pose.theta_rad)
        if geo is None or self.mission is None:
            return self._zero(diag, "idle", "no mission")
        if pose is None or now - inp.pose_t > c.pose_timeout_s or wheels is None or now - inp.wheels_t > c.pose_timeout_s:
            return self._zero(diag, "degraded", "no fresh pose or wheel state")
        x, y, th, v = pose.x_m, pose.y_m, pose.theta_rad, pose.v_mps
        st.last_xy = (x, y)
        plan = self._update_detour(x, y, v, now)
        diag.update(self._obstacle_diag(x, y, plan))
        if st.goal_reached or geo.goal_distance(x, y) < self.mission.goal_tolerance_m:
            st.goal_reached = True
            return 0.0, 0.0, {**diag, "reason": "goal reached"}, ()
        if self.law == "unguided":  # guidance off: a plain rollator (the comparator every law is measured against)
            return self._zero(diag, "idle", "guidance off (law unguided)")
        ref = geo.reference(x, y, th)  # on a detour in force: the detour's heading and curvature
        bref = geo.reference(x, y, th, detour=False) if ref.source == "detour" else ref  # the behavioural map's (ε)
        in_danger = geo.in_danger_zone(x, y)
        diag.update(cell_ix=ref.ix, cell_iy=ref.iy, ref_class=ref.cls, theta_ref_rad=wrap(ref.theta),
                    kappa_ref_1pm=max(-100.0, min(100.0, ref.kappa)), deviation_m=ref.deviation, in_danger_zone=in_danger)
        # ---- exceptions: disengagement after strong opposition (never in a danger zone)
        dt = 0.0 if st.last_t is None else max(0.0, min(0.2, now - st.last_t))
        st.last_t = now
        if now < st.disengaged_until and not in_danger:
            return self._zero(diag, "disengaged", "person opposed guidance")
        opposing = False
        el, er = wheels.effort_left_nm, wheels.effort_right_nm
        if el is not None and er is not None:
            tl0, tr0 = st.last_torque
            opposing = any(e * t < 0 and abs(e) > c.opposition_effort_nm for e, t in ((el, tl0), (er, tr0)))
        st.oppose_s = st.oppose_s + dt if opposing else 0.0
        if st.oppose_s >= c.opposition_time_s and not in_danger:
            st.disengaged_until = now + c.disengage_s
            st.oppose_s = 0.0
            return self._zero(diag, "disengaged", "person opposed guidance", ("disengaged",))
        # ---- an obstacle in the way and no safe detour: say so; steer nobody once the conflict is near (inside a
        # danger zone: go on along the route)
        if plan is not None and plan.status == "blocked" and not in_danger:
            if plan.t_conflict <= c.detour_block_s:
                return self._zero(diag, "blocked", plan.reason[:200])
            diag["reason"] = f"{plan.reason}; {plan.t_conflict:.1f} s away: guiding on"[:200]
        # ---- confidence (never stale)
        conf = inp.confidence
        conf_fresh = conf is not None and now - inp.confidence_t <= c.confidence_timeout_s
        mode = "guiding"
        if conf_fresh:
            assert conf is not None
            eps = epsilon(conf, self.window_classes(bref, pose, conf))
        elif self.law != "behavioural":  # the baselines do not use the classifier
            eps = 0.0
        elif c.safe_behaviour == "max_lambda":
            eps, mode = 0.0, "degraded"
        else:
            return self._zero(diag, "degraded", "no fresh confidence")
        lim = c.torque_limit_nm
        w = self.settings.walker
        if self.law == "baseline":
            r_th, r_k = geo.route_heading_at(x, y, th)
            look = baseline_targets(route_theta=r_th, route_kappa=r_k, signed_deviation=geo.signed_deviation(x, y), v=v,
                                    wheelbase=w.wheelbase_m, track=w.track_m, lookahead=self.bgains.lookahead_m)
            tl, tr, e_l, e_r = baseline_torque(theta=th, alpha_left=wheels.alpha_left_rad, alpha_right=wheels.alpha_right_rad,
                                               heading_to_path=look, deviation=ref.deviation, gains=self.bgains,
                                               diff=self.bdiff, t=now, limit=lim)  # fmt: skip
            diag.update(epsilon=eps, e_beta_left_rad=e_l, e_beta_right_rad=e_r, reason="baseline")
            diag["lambda"] = 1.0
        else:
            if self.law == "fixed-lambda":
                theta_ref, kappa_ref = geo.route_heading_at(x, y, th)
                key: tuple[Any, ...] = ("route",)
                law_eps = 0.0
                diag.update(theta_ref_rad=wrap(theta_ref), kappa_ref_1pm=max(-100.0, min(100.0, kappa_ref)))
            else:
                theta_ref, kappa_ref = ref.theta, ref.kappa
                key = (ref.ix, ref.iy, ref.source)
                law_eps = eps
            law = behavioural_torque(theta=th, v=v, alpha_left=wheels.alpha_left_rad, alpha_right=wheels.alpha_right_rad,
                                     theta_ref=theta_ref, kappa_ref=kappa_ref, epsilon=law_eps, gains=self.gains,
                                     wheelbase=w.wheelbase_m, track=w.track_m, diff=self.diff, t=now, limit=lim,
                                     reference_changed=key != st.last_ref_key)  # fmt: skip
            st.last_ref_key = key
            tl, tr = law.torque_left, law.torque_right
            diag.update(epsilon=eps, e_alpha_left_rad=law.e_alpha_left, e_alpha_right_rad=law.e_alpha_right,
                        e_beta_left_rad=law.e_beta_left, e_beta_right_rad=law.e_beta_right)  # fmt: skip
            diag["lambda"] = law.lam
        if st.blend is not None:  # goal change: blend from the last torque, no jump
            k = (now - st.blend.start) / c.goal_blend_s if c.goal_blend_s > 0 else 1.0
            if k >= 1.0:
                st.blend = None
            else:
                tl = (1 - k) * st.blend.torque[0] + k * tl
                tr = (1 - k) * st.blend.torque[1] + k * tr
        if not (math.isfinite(tl) and math.isfinite(tr)):
            return 0.0, 0.0, {**diag, "mode": "degraded", "reason": "non-finite torque"}, ()
        return max(-lim, min(lim, float(tl))), max(-lim, min(lim, float(tr))), {**diag, "mode": mode}, ()

    def _obstacle_diag(self, x: float, y: float, plan: DetourPlan | None) -> dict[str, Any]:
        obs = self.state.obstacles
        near = min((math.hypot(o.x_m - x, o.y_m - y) for o, _e in obs.values()), default=-1.0)
        det = plan.detour.label[:200] if plan is not None and plan.detour is not None else None
        return {"obstacles": len(obs), "detour_id": det, "obstacle_distance_m": near}

    def window_classes(self, ref: Reference, pose: Pose, conf: Confidence) -> tuple[str, ...]:
        """The classes ε sums over, for the classified window ``conf`` (see :mod:`shared.guidance.confidence`)."""
        wref = ref
        geo = self.geo
        if self.rule.epsilon_cell == "window" and geo is not None:
            # the window's reference is computed once per confidence (and again when the detours change, which a
            # rejoin's heading follows); ``ref.theta`` only picks the branch of θ*, which no class depends on
            c = self._wref
            if c is not None and c[0] is conf and c[1] is geo and c[2] is geo.detours:
                wref = c[3]
            else:
                wref = geo.reference(conf.x_m, conf.y_m, ref.theta, detour=False)
                self._wref = (conf, geo, geo.detours, wref)
        heading = pose.theta_rad if self.rule.accept_modes else ref.theta
        return accepted_classes(wref, heading, self.rule)
