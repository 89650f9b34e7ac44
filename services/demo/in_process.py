"""``humanav demo --in-process``: the demo's runs in one process, in lock-step, without the bus.

For parameter studies and ablations (a whole table in seconds instead of minutes): per run
the same :class:`shared.sim.scenario.SimWorld` as the motor bridge's sim driver, the same
:class:`shared.behaviour.reconstruction.PathReconstructor`, classifier model and
:class:`shared.guidance.guidance.Guidance` state machine as the controller service, the mission from
:func:`shared.guidance.missions.route_mission` as the API builds it. Every simulator step
(``sim.rate_hz``) the controller sees that step's pose and wheel state, and the torque it
returns is applied on the next step (the motor bridge's one-tick delay).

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


def run_in_process(spec: Any, ctx: dict[str, Any]) -> dict[str, Any]:
    """One run (a :class:`services.demo.plan.RunSpec`): returns the same metrics as a real-stack run."""
    from shared.sim.metrics import RunRecord, mode_code, run_metrics
    from shared.behaviour.reconstruction import PathReconstructor
    from shared.guidance.missions import route_mission
    from shared.sim.scenario import ScenarioError, SimWorld
    from shared.settings import SimScenario

    from services.demo.plan import controller_overrides

    s = ctx["settings"].model_copy(deep=True)
    for k, v in controller_overrides(spec.controller).items():  # as the real demo's per-run environment
        setattr(s.controller, k, v)
    fmap = ctx["maps"][spec.map]
    bmap, model = ctx["bmaps"][spec.map], ctx["model"]
    sc = SimScenario(**spec.scenario)
    world = SimWorld(s, sc, fmap=fmap)
    mission = route_mission(fmap, bmap, (float(sc.start[0]), float(sc.start[1])), sc.goal, mission_id=f"inproc-{spec.index}",
                            robot_id=ROBOT, model=model, goal_tolerance_m=s.controller.goal_tolerance_m)  # fmt: skip
    guidance = Guidance(s)
    guidance.set_mission(mission, 0.0)
    conf, conf_t = None, -math.inf
    rec = PathReconstructor(n=s.windows.n, ds=s.windows.ds_m)
    dt = 1.0 / s.sim.rate_hz
    lim = min(s.motor.torque_limit_nm, s.controller.torque_limit_nm)
    timeout = ctx["timeout"]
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
                       notes=["in-process: ground-truth pose, no bus"], first_window_s=t_window)  # fmt: skip
    out = run_metrics(record, s.sim.perception_threshold_nm, s.controller.goal_tolerance_m)
    out.update(duration_s=round(float(t_end), 2), mission_via="in-process")
    ctx["records"][spec.label] = record
    return out
