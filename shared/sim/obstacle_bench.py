"""``humanav bench detour``: what the perception → detour → command path costs the control loop (results returned,
never asserted).

The in-process crossing runs (the demo's ``crossing`` people, ``people`` of them) are stepped at ``sim.rate_hz``
with the guidance of the controller; perception (the simulated range sensor and the tracker of the perception
service) runs every ``1 / perception.rate_hz``. Timed with ``time.perf_counter``:

- ``control_step`` — per control step, what the controller computes: the obstacle messages that arrived since
  the last step (:meth:`Guidance.set_obstacle`) plus :meth:`Guidance.step` (which replans the detour when the
  obstacles changed), with the people and, over the same runs and steps, **without** them (``baseline``: the
  same worlds, nobody else in them). ``added_p99_ms`` = p99 with − p99 without (wall clock); ``*_cpu`` the same
  in this thread's CPU time (what the code costs, whatever else the machine runs).
- ``perception_frame`` — per perception frame: sensor + tracker + the obstacle messages (in its own process
  on the walker, so not on the control loop; reported for the path's latency).
- ``path_ms`` — per frame, perception frame + the next control step: detection → command, computation only
  (the bus adds its transport, see ``humanav bench loop --scenario crossing``).

The classifier is replaced by a constant confidence (the same for both: ε costs the same whatever its value).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np


def _stats(ms: list[float]) -> dict[str, float | int | None]:
    if not ms:
        return {"n": 0, "p50_ms": None, "p99_ms": None, "max_ms": None}
    a = np.asarray(ms)
    return {"n": len(a), "p50_ms": round(float(np.percentile(a, 50)), 4), "p99_ms": round(float(np.percentile(a, 99)), 4),
            "max_ms": round(float(a.max()), 4)}  # fmt: skip


def _run(settings: Any, scenario: dict[str, Any], fmap: Any, mission: Any, seconds: float,
         people: bool) -> dict[str, list[float]]:  # fmt: skip
    from shared.bus.messages import Confidence, Pose, WheelState
    from shared.guidance.detour import WallCheck
    from shared.guidance.guidance import Guidance, GuidanceInputs
    from shared.guidance.tracking import Tracker, TrackerParams, relative_detections
    from shared.settings import SimScenario
    from shared.sim.range_sensor import RangeSensor, RangeSensorParams
    from shared.sim.scenario import SimWorld

    sc = dict(scenario)
    if not people:
        sc["pedestrians"] = []
    world = SimWorld(settings, SimScenario(**sc), fmap=fmap)
    g = Guidance(settings, fmap=fmap)
    g.set_mission(mission, 0.0)
    p = settings.perception
    sensor = RangeSensor(RangeSensorParams.from_settings(p), WallCheck(fmap), seed=p.seed)
    tracker = Tracker(TrackerParams.from_settings(p))
    dt, period = 1.0 / settings.sim.rate_hz, 1.0 / p.rate_hz
    conf = Confidence(seq=0, p_left=0.05, p_right=0.05, p_straight=0.9, latent=[0.0] * 5)
    tl = tr = 0.0
    next_frame = 0.0
    pending: list[Any] = []
    out: dict[str, list[float]] = {"step": [], "frame": [], "path": [], "step_cpu": []}
    frame_ms: float | None = None
    for i in range(int(seconds / dt)):
        world.step(dt, tl, tr)
        t, st = world.t, world.state
        if people and t >= next_frame:
            next_frame = t + period
            t0 = time.perf_counter()
            meas = sensor.detect(st.x, st.y, st.theta, world.peds)
            dets = relative_detections([(dx, dy) for _i, dx, dy in meas], (st.x, st.y, st.theta), offset=p.offset_m,
                                       radius=p.person_radius_m, sigma=max(p.sigma_m, 0.02))  # fmt: skip
            tracker.update(dets, t)
            pending = tracker.obstacles(t, ttl_s=p.obstacle_ttl_s)
            frame_ms = (time.perf_counter() - t0) * 1e3
            out["frame"].append(frame_ms)
        pose = Pose(seq=i, x_m=st.x, y_m=st.y, theta_rad=st.theta, v_mps=min(st.v, 19.0))
        wheels = WheelState(seq=i, alpha_left_rad=st.alpha_l, alpha_right_rad=st.alpha_r, effort_left_nm=0.0, effort_right_nm=0.0)
        inputs = GuidanceInputs(pose=pose, pose_t=t, wheels=wheels, wheels_t=t, confidence=conf, confidence_t=t)
        t0, c0 = time.perf_counter(), time.thread_time()
        for o in pending:
            g.set_obstacle(o, t)
        o_out = g.step(inputs, t)
        step_ms = (time.perf_counter() - t0) * 1e3
        out["step_cpu"].append((time.thread_time() - c0) * 1e3)
        pending = []
        out["step"].append(step_ms)
        if frame_ms is not None:
            out["path"].append(frame_ms + step_ms)
            frame_ms = None
        lim = settings.controller.torque_limit_nm
        tl, tr = max(-lim, min(lim, o_out.torque_left)), max(-lim, min(lim, o_out.torque_right))
        if world.goal_reached_t is not None:
            break
    return out


def detour_bench(settings: Any, *, map_name: str = "cross", people: int = 5, seconds: float = 25.0,
                 seed: int = 0) -> dict[str, Any]:  # fmt: skip
    """The cost of the perception → detour → command path (see module docstring) over ``people`` crossing runs."""
    from shared.bmap.artefact import default_bmap_path
    from shared.guidance.missions import bench_mission
    from shared.maps.loading import load_map
    from shared.sim.scenario import DEMO_SCENARIOS, scenario_pedestrians

    fmap = load_map(map_name)
    base = dict(DEMO_SCENARIOS[map_name])
    mission, fallback = bench_mission(fmap, (float(base["start"][0]), float(base["start"][1])), base["goal"],
                                      mission_id="bench-detour", bmap_path=default_bmap_path(map_name))  # fmt: skip
    with_: dict[str, list[float]] = {"step": [], "frame": [], "path": [], "step_cpu": []}
    without: dict[str, list[float]] = {"step": [], "frame": [], "path": [], "step_cpu": []}
    t0 = time.perf_counter()
    for k in range(people):
        sc = {**base, "map": map_name, "profile": "diligent", "seed": seed + k,
              "pedestrians": scenario_pedestrians("crossing", map_name, k, seed)}  # fmt: skip
        for dst, flag in ((without, False), (with_, True)):  # the same world, same steps, without then with the people
            r = _run(settings, sc, fmap, mission, seconds, flag)
            for key in dst:
                dst[key].extend(r[key])
    a, b = _stats(with_["step"]), _stats(without["step"])
    ac, bc = _stats(with_["step_cpu"]), _stats(without["step_cpu"])
    added = None if a["p99_ms"] is None or b["p99_ms"] is None else round(float(a["p99_ms"]) - float(b["p99_ms"]), 4)  # type: ignore[arg-type]
    added_cpu = None if ac["p99_ms"] is None or bc["p99_ms"] is None else round(float(ac["p99_ms"]) - float(bc["p99_ms"]), 4)  # type: ignore[arg-type]
    return {
        "map": map_name,
        "runs": people,
        "control_step": a,
        "control_step_baseline": b,
        "added_p99_ms": added,
        "control_step_cpu": ac,
        "control_step_baseline_cpu": bc,
        "added_p99_cpu_ms": added_cpu,
        "perception_frame": _stats(with_["frame"]),
        "path_ms": _stats(with_["path"]),
        "goal_added_p99_le_5ms": None if added is None else added <= 5.0,
        "mission": "route-only (" + fallback[:80] + ")" if fallback else "route reference",
        "wall_s": round(time.perf_counter() - t0, 1),
    }
