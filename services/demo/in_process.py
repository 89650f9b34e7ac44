"""``humanav demo --in-process``: the demo's runs in one process, in lock-step, without the bus.

For parameter studies and ablations (a whole table in seconds instead of minutes): per run
the same :class:`shared.sim.scenario.SimWorld` as the motor bridge's sim driver, the same
:class:`shared.behaviour.reconstruction.PathReconstructor`, classifier model and
:class:`shared.guidance.guidance.Guidance` state machine as the controller service, the mission from
:func:`shared.guidance.missions.route_mission` as the API builds it. Every simulator step
(``sim.rate_hz``) the controller sees that step's pose and wheel state, and the torque it
returns is applied on the next step (the motor bridge's one-tick delay).

With other people in the scenario, perception runs in lock-step too: every ``1 / perception.rate_hz``
the source of ``perception.source`` (``sim``: the simulated range sensor on the world's people; ``scan``: a
simulated laser scan, clustered) feeds the same :class:`shared.guidance.tracking.Tracker` as the perception
service, and its obstacles go to the guidance as the controller would pass them on.

Not the real stack: no processes, no message loss or latency, and the pose is the simulator's
ground truth (no localiser, so no localisation error is reported). The numbers of record are
those of ``humanav demo``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from shared.bus.messages import Pose, WheelState
from shared.guidance.confidence import window_confidence
from shared.guidance.guidance import Guidance, GuidanceInputs

ROBOT = "walker1"


def _clip(v: float, lim: float) -> float:
    return max(-lim, min(lim, float(v)))


class InProcessPerception:
    """The perception service's work on the simulated world, in lock-step (see module docstring)."""

    def __init__(self, settings: Any, fmap: Any, seed: int) -> None:
        from shared.guidance.detour import WallCheck
        from shared.guidance.tracking import ScanParams, Tracker, TrackerParams
        from shared.sim.range_sensor import RangeSensor, RangeSensorParams

        p = settings.perception
        self.settings = settings
        self.source = p.source
        self.walls = WallCheck(fmap)
        self.sensor = RangeSensor(RangeSensorParams.from_settings(p), self.walls, seed=p.seed + seed)
        self.scan_params = ScanParams.from_settings(p)
        self.tracker = Tracker(TrackerParams.from_settings(p))
        self.period = 1.0 / p.rate_hz
        self.next_t = 0.0
        self.rng = np.random.default_rng(p.seed + seed + 4242)

    def step(self, t: float, world: Any) -> list[Any]:
        """The obstacles published at time ``t`` (none between frames)."""
        from shared.guidance.tracking import relative_detections, scan_detections
        from shared.sim.range_sensor import simulate_scan

        if t + 1e-9 < self.next_t or self.source == "none":
            return []
        self.next_t = t + self.period
        st = world.state
        p = self.settings.perception
        if self.source == "scan":
            sim = self.settings.sim
            ang, rng = simulate_scan(self.walls.checker.segments, world.peds, (st.x, st.y, st.theta), beams=sim.laser_beams,
                                     fov_rad=sim.laser_fov_rad, range_m=sim.laser_range_m, sigma_m=sim.laser_sigma_m,
                                     offset_m=sim.laser_offset_m, rng=self.rng)  # fmt: skip
            dets, _wide = scan_detections(ang, rng, 0.05, sim.laser_range_m, (st.x, st.y, st.theta),
                                          (sim.laser_offset_m, 0.0, 0.0), self.scan_params, self.walls)  # fmt: skip
        else:
            meas = self.sensor.detect(st.x, st.y, st.theta, world.peds)
            dets = relative_detections([(dx, dy) for _i, dx, dy in meas], (st.x, st.y, st.theta), offset=p.offset_m,
                                       radius=p.person_radius_m, sigma=max(p.sigma_m, 0.02))  # fmt: skip
        self.tracker.update(dets, t)
        return self.tracker.obstacles(t, ttl_s=p.obstacle_ttl_s, robot_id=ROBOT, source=self.source)


def run_in_process(spec: Any, ctx: dict[str, Any]) -> dict[str, Any]:
    """One run (a :class:`services.demo.plan.RunSpec`): returns the same metrics as a real-stack run."""
    from services.demo.plan import controller_overrides, run_time_limit
    from shared.behaviour.reconstruction import PathReconstructor
    from shared.guidance.missions import route_mission
    from shared.settings import SimScenario
    from shared.sim.metrics import RunRecord, mode_code, run_metrics
    from shared.sim.scenario import ScenarioError, SimWorld

    s = ctx["settings"].model_copy(deep=True)
    for k, v in controller_overrides(spec.controller).items():  # as the real demo's per-run environment
        setattr(s.controller, k, v)
    fmap = ctx["maps"][spec.map]
    bmap, model = ctx["bmaps"][spec.map], ctx["model"]
    sc = SimScenario(**spec.scenario)
    world = SimWorld(s, sc, fmap=fmap)
    mission = route_mission(fmap, bmap, (float(sc.start[0]), float(sc.start[1])), sc.goal, mission_id=f"inproc-{spec.index}",
                            robot_id=ROBOT, model=model, goal_tolerance_m=s.controller.goal_tolerance_m)  # fmt: skip
    guidance = Guidance(s, fmap=fmap)
    guidance.set_mission(mission, 0.0)
    perception = InProcessPerception(s, fmap, spec.person) if len(world.crowd) else None
    ped_ids = [p.id for p in world.crowd.pedestrians]
    ped_index = {pid: k for k, pid in enumerate(ped_ids)}
    peds, obstacles = [], []
    conf, conf_t = None, -math.inf
    rec = PathReconstructor(n=s.windows.n, ds=s.windows.ds_m)
    dt = 1.0 / s.sim.rate_hz
    lim = min(s.motor.torque_limit_nm, s.controller.torque_limit_nm)
    timeout = run_time_limit(spec, ctx)
    tl = tr = 0.0
    torque, truth, diag, events = [], [], [], []
    prev: tuple[float, float] | None = None
    t_end: float | None = None
    t_window: float | None = None  # the first classified window, s after the start
    i = 0
    while True:
        step = world.step(dt, tl, tr)
        t = world.t
        st = world.state
        v = 0.0 if prev is None else math.hypot(st.x - prev[0], st.y - prev[1]) / dt
        prev = (st.x, st.y)
        pose = Pose(robot_id=ROBOT, seq=i, x_m=st.x, y_m=st.y, theta_rad=st.theta, v_mps=min(v, 19.0), odom_seq=i)
        wheels = WheelState(robot_id=ROBOT, seq=i, alpha_left_rad=st.alpha_l, alpha_right_rad=st.alpha_r,
                            effort_left_nm=_clip(step.act.effort_l, 999.0),
                            effort_right_nm=_clip(step.act.effort_r, 999.0))  # fmt: skip
        if perception is not None:
            for o in perception.step(t, world):
                guidance.set_obstacle(o, t)
        win = rec.push(t, st.x, st.y, st.theta) if world.started else None
        if win is not None:
            conf = window_confidence(model, win.features, robot_id=ROBOT, seq=i, x_m=float(win.x), y_m=float(win.y))
            conf_t = t
            if t_window is None:
                t_window = t - world.t_start
        out = guidance.step(GuidanceInputs(pose=pose, pose_t=t, wheels=wheels, wheels_t=t, confidence=conf,
                                           confidence_t=conf_t), t)  # fmt: skip
        cl, cr, d = out.torque_left, out.torque_right, out.diag
        i += 1
        if world.started:
            t0 = world.t_start
            # the torque applied during this step is the command of the previous one
            torque.append((t - t0, tl, tr))
            truth.append((t - t0, st.x, st.y, st.theta))
            diag.append((t - t0, mode_code(d["mode"]), float(d.get("lambda", 0.0)), float(d.get("epsilon", 0.0)),
                         float(bool(d.get("in_danger_zone", False)))))  # fmt: skip
            events.extend((t - t0, k, msg) for k, msg in step.events)
            if ped_ids:
                peds.extend((t - t0, ped_index[q.id], q.x, q.y, q.radius) for q in world.peds)
                obstacles.append((t - t0, float(d.get("obstacles", 0)), float(d.get("detour_id") is not None)))
            el = t - t0
            if world.goal_reached_t is not None and el - world.goal_reached_t > 0.5:
                t_end = world.goal_reached_t + 0.5
            elif world.person.arrived and world.person.v == 0.0 and el > 0.5:
                t_end = el
            elif el > timeout:
                t_end = timeout
            if t_end is not None:
                break
        elif t > 60.0:
            raise ScenarioError("the simulated person never started")
        tl, tr = _clip(cl, lim), _clip(cr, lim)
    record = RunRecord(map=spec.map, profile=spec.profile, controller=spec.controller, person=spec.person,
                       torque=np.asarray(torque, float).reshape(-1, 3), truth=np.asarray(truth, float).reshape(-1, 4),
                       diag=np.asarray(diag, float).reshape(-1, 5), route=np.column_stack([mission.route_x_m, mission.route_y_m]),
                       goal=(mission.goal_x_m, mission.goal_y_m), events=events, duration_s=float(t_end),
                       notes=["in-process: ground-truth pose, no bus"], peds=np.asarray(peds, float).reshape(-1, 5),
                       ped_ids=ped_ids, ped_roles=[p.role for p in world.crowd.pedestrians], first_window_s=t_window,
                       obstacles=np.asarray(obstacles, float).reshape(-1, 3))  # fmt: skip
    out = run_metrics(record, s.sim.perception_threshold_nm, s.controller.goal_tolerance_m,
                      pedestrian_kw={"body_radius_m": s.walker.body_radius_m, "body_offset_m": s.walker.body_offset_m})
    out.update(duration_s=round(float(t_end), 2), mission_via="in-process")
    ctx["records"][spec.label] = record
    return out
