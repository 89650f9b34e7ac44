"""The demo through the real stack: every run as real processes on one loopback router.

For each run the motor bridge runs with the ``sim`` driver (the scenario in ``HUMANAV_SIM__SCENARIO``),
the localiser with the scenario's start as its initial pose, and the reconstructor, classifier and
controller (``HUMANAV_CONTROLLER__LAW``). The destination is sent as a user would: ``POST
/robots/<id>/destination`` to the API when services/api exists, else the Mission of
:func:`shared.guidance.missions.bench_mission` is published on the bus (a route-only mission when no
behavioural-map route reference is available, noted in the run).

Runs execute in ``parallel`` :class:`Slot` s (robots ``walker1``, ``walker2`` … on the same router, each
with its own services). The classifier (and the API) stay up; the services that read the run's scenario
(:data:`SERVICES_PER_RUN`) are restarted for every run, the others (:data:`SERVICES_PER_SLOT`) when the
law changes. :class:`Recorder` keeps what a robot publishes; :func:`run_one` turns it into the run's metrics.
"""

from __future__ import annotations

import json
import math
import secrets
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from services.demo.plan import RunSpec, controller_overrides, failed_run, run_time_limit
from services.registry import DEFAULT_SERVICES

# the services that read the run's scenario (the simulated walker and person; the start pose): restarted each run
SERVICES_PER_RUN = ("localiser", "motor-bridge")
# the rest of the guidance loop but the classifier (started once per slot): kept up, reset by the new mission;
# restarted when the controller law changes
SERVICES_PER_SLOT: tuple[str, ...] = tuple(s.name for s in DEFAULT_SERVICES
                                           if s.name not in (*SERVICES_PER_RUN, "classifier", "api"))  # fmt: skip
# diagnostics fields a controller of before the obstacle handling did not send (recorded as None then)
OPTIONAL_FIELDS = ("obstacles", "detour_id", "roles")

Results = list[tuple[int, dict[str, Any]]]  # (RunSpec.index, run metrics or {"error": …})


def say_stderr(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def progress_line(spec: RunSpec, r: dict[str, Any], seconds: float) -> str:
    """The one line said when a run ends."""
    if "error" in r:
        return f"  {spec.label}: error: {r['error'][:300]}"
    loc = f", loc {r['localisation_rms_m']}" if r.get("localisation_rms_m") is not None else ""
    return (f"  {spec.label}: goal {'yes' if r['goal_reached'] else 'no'}, interv {r['intervention_fraction']}, "
            f"diseng {r['disengagements']}, coll {r['collisions']}{loc} ({seconds:.1f} s)")  # fmt: skip


@dataclass
class Recorder:
    """Everything one robot's run publishes, stamped with wall time (thread-safe appends)."""

    torque: list[tuple[float, float, float]] = field(default_factory=list)
    truth: list[tuple[float, int, float, float, float]] = field(default_factory=list)
    poses: list[tuple[float, int, float, float]] = field(default_factory=list)
    diag: list[tuple[float, str, float, float, bool, str | None]] = field(default_factory=list)
    events: list[tuple[float, str, str]] = field(default_factory=list)
    missions: list[Any] = field(default_factory=list)
    windows: list[tuple[float]] = field(default_factory=list)  # confidence stamps: when windows were classified
    peds: list[tuple[float, list[str], list[float], list[float], list[float], list[str]]] = field(default_factory=list)
    obstacles: list[tuple[float, int, Any, str | None]] = field(default_factory=list)  # (t, kept, detour id, mission)
    lock: threading.Lock = field(default_factory=threading.Lock)
    active: bool = False

    def reset(self) -> None:
        with self.lock:
            for name in ("torque", "truth", "poses", "diag", "events", "missions", "windows", "peds", "obstacles"):
                getattr(self, name).clear()
            self.active = True

    def attach(self, bus: Any) -> None:
        """Subscribe; the 100 Hz streams are read as plain msgpack (cheap: the recorder must not load the CPU)."""
        import msgpack

        from shared.bus.messages import Mission, SimEvent

        k = bus.keys

        def add(name: str, item: Any) -> None:
            if self.active:
                with self.lock:
                    getattr(self, name).append(item)

        def raw(key: str, name: str, fields: tuple[str, ...]) -> None:
            def on_sample(sample: Any) -> None:
                if not self.active:
                    return
                try:
                    d = msgpack.unpackb(sample.payload.to_bytes(), raw=False)
                    if d.get("robot_id") != k.robot_id:
                        return
                    add(name, tuple(d.get(f) if f in OPTIONAL_FIELDS else d[f] for f in fields))
                except Exception:  # noqa: BLE001 - a malformed sample is not recorded
                    return

            bus.session.declare_subscriber(key, on_sample)

        raw(k.motor_state, "torque", ("stamp_s", "applied_left_nm", "applied_right_nm"))
        raw(k.sim_person, "truth", ("stamp_s", "seq", "x_m", "y_m", "theta_rad"))
        raw(k.pose, "poses", ("stamp_s", "odom_seq", "x_m", "y_m"))
        raw(k.controller_diag, "diag", ("stamp_s", "mode", "lambda", "epsilon", "in_danger_zone", "mission_id"))
        raw(k.confidence, "windows", ("stamp_s",))
        raw(k.controller_diag, "obstacles", ("stamp_s", "obstacles", "detour_id", "mission_id"))
        raw(k.sim_pedestrians, "peds", ("stamp_s", "ids", "x_m", "y_m", "radius_m", "roles"))
        bus.subscribe(k.sim_event, SimEvent, lambda m: add("events", (m.stamp_s, m.kind, m.detail)))
        bus.subscribe(k.mission, Mission, lambda m: add("missions", m))

    def first_event(self, kind: str) -> float | None:
        with self.lock:
            return next((t for t, k, _ in self.events if k == kind), None)

    def to_record(self, spec: RunSpec, t0: float, t_end: float, goal: tuple[float, float], mission_id: str | None,
                  notes: list[str]) -> Any:
        import numpy as np

        from shared.sim.metrics import RunRecord, mode_code

        with self.lock:
            torque = np.array([(t - t0, a, b) for t, a, b in self.torque if t >= t0], float).reshape(-1, 3)
            truth_rows = [(t - t0, x, y, th) for t, _s, x, y, th in self.truth if t >= t0]
            by_seq = {s: (x, y) for _t, s, x, y, _th in self.truth}
            errs = [(t - t0, math.hypot(x - by_seq[s][0], y - by_seq[s][1])) for t, s, x, y in self.poses
                    if t >= t0 and s in by_seq]  # fmt: skip
            diag = np.array([(t - t0, mode_code(m), lam, eps, float(dz)) for t, m, lam, eps, dz, mid in self.diag
                             if t >= t0 and (mission_id is None or mid == mission_id)], float).reshape(-1, 5)  # fmt: skip
            events = [(t - t0, k, d) for t, k, d in self.events if t >= t0 - 0.5]
            first_window = next((w[0] - t0 for w in self.windows if w[0] >= t0), None)
            mission = next((m for m in reversed(self.missions) if mission_id is None or m.mission_id == mission_id), None)
            ped_ids: list[str] = []
            roles: dict[str, str] = {}
            ped_rows = []
            for t, ids, xs, ys, rs, rl in self.peds:
                if t < t0:
                    continue
                for j, pid in enumerate(ids):
                    if pid not in roles:
                        ped_ids.append(pid)
                        roles[pid] = rl[j] if rl and j < len(rl) else "crossing"
                    ped_rows.append((t - t0, ped_ids.index(pid), xs[j], ys[j], rs[j]))
            obstacles = np.array([(t - t0, n or 0, float(det is not None)) for t, n, det, mid in self.obstacles
                                  if t >= t0 and (mission_id is None or mid == mission_id)], float).reshape(-1, 3)  # fmt: skip
        route = np.column_stack([mission.route_x_m, mission.route_y_m]) if mission is not None else np.zeros((0, 2))
        return RunRecord(map=spec.map, profile=spec.profile, controller=spec.controller, person=spec.person, torque=torque,
                         truth=np.array(truth_rows, float).reshape(-1, 4), loc_err=np.array(errs, float).reshape(-1, 2),
                         diag=diag, route=route, goal=goal, events=events, duration_s=t_end - t0, notes=notes,
                         peds=np.array(ped_rows, float).reshape(-1, 5), ped_ids=ped_ids,
                         ped_roles=[roles[p] for p in ped_ids], obstacles=obstacles, first_window_s=first_window)  # fmt: skip


def _post_destination(port: int, token: str, robot_id: str, map_id: str, goal: Any) -> tuple[str | None, str]:
    import httpx

    body: dict[str, Any] = {"map_id": map_id}
    if isinstance(goal, str):
        body["place"] = goal
    else:
        body["x"], body["y"] = float(goal[0]), float(goal[1])
    try:
        r = httpx.post(f"http://127.0.0.1:{port}/robots/{robot_id}/destination", json=body,
                       headers={"Authorization": f"Bearer {token}"}, timeout=15.0)  # fmt: skip
    except httpx.HTTPError as exc:
        return None, f"POST failed: {exc}"
    if r.status_code != 201:
        return None, f"POST /robots/{robot_id}/destination → {r.status_code}: {r.text[:200]}"
    return r.json()["mission_id"], "api"


def _map_files(spec_map: str) -> dict[str, tuple[str, bytes]]:
    """The upload form of a map file as a user would send it: the file, and for a ROS ``.yaml`` its image."""
    from shared.maps.ros import ros_image_path

    path = Path(spec_map)
    files = {"file": (path.name, path.read_bytes())}
    if path.suffix.lower() in (".yaml", ".yml"):
        img = ros_image_path(path)
        files["image"] = (img.name, img.read_bytes())
    return files


def register_map(port: int, token: str, spec_map: str, fmap: Any, *, timeout_s: float = 600.0) -> tuple[str, str | None]:
    """A map the API does not know (a file, not a bundled name) made known as a user would: uploaded (``POST
    /maps``) and its behavioural map built (``POST /maps/{id}/behavioural-maps``, waited for). (the API's map id,
    None) — or (``spec_map``, why not) when it cannot be: the runs then send their missions on the bus, noted."""
    import httpx

    from services.api.client import build_behavioural_map

    auth = {"Authorization": f"Bearer {token}"}
    base = f"http://127.0.0.1:{port}"
    try:
        with httpx.Client(base_url=base, headers=auth, timeout=60.0) as c:
            r = c.post("/maps", files=_map_files(spec_map))
            if r.status_code != 201:
                return spec_map, f"POST /maps ({spec_map}) → {r.status_code}: {r.text[:200]}"
            map_id = r.json()["id"]
            if r.json()["content_hash"] != fmap.content_hash():
                return spec_map, f"the API read {spec_map} as other walls than the services do (content hash differs)"
            j = build_behavioural_map(c, map_id, timeout_s=timeout_s)
            if j["state"] == "done":
                return map_id, None
            if j["state"] == "refused":
                return spec_map, f"POST /maps/{map_id}/behavioural-maps → {j['status_code']}: {j['detail']}"
            if j["state"] == "timeout":
                return spec_map, f"the API's behavioural-map build of {map_id} took more than {timeout_s:g} s"
            return spec_map, f"the API's behavioural-map build of {map_id} {j['state']}: {str(j.get('error'))[:200]}"
    except (OSError, httpx.HTTPError, ValueError, KeyError) as exc:
        return spec_map, f"cannot register {spec_map} with the API: {exc}"


class Slot:
    """One robot on the shared router: its persistent services and its recorder."""

    def __init__(self, robot_id: str, port: int, log_dir: Path, stream: Any, base_env: dict[str, str]) -> None:
        from services.launcher import Stack

        self.robot_id = robot_id
        self.preferred = "behavioural"
        self.stack = Stack(port=port, robot_id=robot_id, env=base_env, log_dir=log_dir / robot_id, stream=stream)
        self.rec = Recorder()
        self.env: dict[str, dict[str, str]] = {}  # per-slot service → the env it was started with
        self._bus_cm: Any = None
        self.bus: Any = None

    def open(self) -> None:
        from shared.bus.keys import Keys
        from shared.bus.session import open_bus
        from shared.settings import BusSettings

        self._bus_cm = open_bus(BusSettings(robot_id=self.robot_id, connect=[self.stack.endpoint]),
                                keys=Keys(self.robot_id), wait_s=20)  # fmt: skip
        self.bus = self._bus_cm.__enter__()
        self.rec.attach(self.bus)

    def publish(self, key: str, msg: Any) -> None:
        pub = self.bus.publisher(key, type(msg), drop=False)
        time.sleep(0.1)
        pub.put(msg)

    def close(self) -> None:
        try:
            if self._bus_cm is not None:
                self._bus_cm.__exit__(None, None, None)
        finally:
            self.stack.close()


def _run_env(spec: RunSpec, settings: Any) -> dict[str, str]:
    sc = spec.scenario
    return {
        "HUMANAV_MAPS__ACTIVE": spec.map,
        "HUMANAV_MOTOR__DRIVER": "sim",
        "HUMANAV_SIM__SCENARIO": json.dumps(sc),
        "HUMANAV_LOCALISER__INITIAL_POSE": json.dumps([float(v) for v in sc["start"][:3]]),
        **{f"HUMANAV_CONTROLLER__{k.upper()}": v for k, v in controller_overrides(spec.controller).items()},
    }


def run_one(slot: Slot, spec: RunSpec, ctx: dict[str, Any]) -> dict[str, Any]:
    """One run in one slot: (re)start the per-run services, send the destination, record until done."""
    from services.launcher import LaunchError
    from shared.guidance.missions import bench_mission
    from shared.sim.metrics import run_metrics
    from shared.sim.scenario import resolve_point

    settings, fmap = ctx["settings"], ctx["maps"][spec.map]
    notes: list[str] = []
    env = _run_env(spec, settings)
    per_run, per_slot = list(SERVICES_PER_RUN), list(SERVICES_PER_SLOT)
    for n in reversed(SERVICES_PER_RUN):
        slot.stack.stop(n)
    starting = list(per_run)
    slot_env = {k: v for k, v in env.items() if k.startswith(("HUMANAV_MAPS__", "HUMANAV_CONTROLLER__"))}
    for n in per_slot:
        if slot.env.get(n) != slot_env or n not in slot.stack.children or not slot.stack.children[n].alive():
            slot.stack.stop(n)
            starting.append(n)
            slot.env[n] = slot_env
    slot.rec.reset()
    go = ctx["out"] / "logs" / f"go-{spec.index}"
    go.unlink(missing_ok=True)
    env["HUMANAV_SIM__SCENARIO"] = json.dumps({**spec.scenario, "start_file": str(go.resolve())})
    for n in starting:
        slot.stack.start_service(n, extra_env=env)
    t_launch = time.time()
    names = per_run + per_slot
    try:
        slot.stack.wait_alive(names, timeout=60)
    except LaunchError as exc:
        return {"map": spec.map, "profile": spec.profile, "controller": spec.controller, "error": str(exc)[:2000]}
    timing = {"alive_s": round(time.time() - t_launch, 2)}
    sc = spec.scenario
    goal = resolve_point(fmap, sc["goal"])
    # wait for a pose, then send the destination as a user would
    deadline = time.monotonic() + 15
    while not slot.rec.poses and time.monotonic() < deadline:
        time.sleep(0.02)
    timing["pose_s"] = round(time.time() - t_launch, 2)
    mission_id: str | None = None
    via = ""
    if ctx.get("api_port") and not ctx.get("no_api"):
        map_id = ctx.get("api_maps", {}).get(spec.map, spec.map)
        mission_id, via = _post_destination(ctx["api_port"], ctx["api_token"], slot.robot_id, map_id, sc["goal"])
        if mission_id is None:
            notes.append(via)
    if mission_id is None:
        mission_id = f"demo-{spec.index}-{secrets.token_hex(3)}"
        # the Mission a user's destination would produce, built here (no API); else the route alone, noted
        m, fallback = bench_mission(fmap, (float(sc["start"][0]), float(sc["start"][1])), sc["goal"],
                                    mission_id=mission_id, robot_id=slot.robot_id,
                                    bmap_path=ctx["bmap_paths"][spec.map])  # fmt: skip
        if fallback:
            notes.append(f"route-only mission (no behavioural-map route reference: {fallback[:160]})")
        slot.publish(slot.bus.keys.mission, m)
        via = "bus"
    timing["sent_s"] = round(time.time() - t_launch, 2)
    # the controller has the mission once its diagnostics name it
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        with slot.rec.lock:
            ok = any(d[5] == mission_id for d in slot.rec.diag)
        if ok:
            break
        time.sleep(0.02)
    else:
        notes.append("controller never reported the mission")
    timing["accepted_s"] = round(time.time() - t_launch, 2)
    go.touch()  # the person starts walking
    t_start = None
    deadline = time.monotonic() + max(20.0, sc.get("start_delay_s", 0) + 15)
    while t_start is None and time.monotonic() < deadline:
        t_start = slot.rec.first_event("start")
        time.sleep(0.05)
    if t_start is None:
        return {"map": spec.map, "profile": spec.profile, "controller": spec.controller,
                "error": "the simulated person never started (no sim/event start)"}  # fmt: skip
    with slot.rec.lock:
        if not any(d[5] == mission_id for d in slot.rec.diag if d[0] <= t_start):
            notes.append(f"mission reached the controller after the person started ({t_start - t_launch:.1f} s after launch)")
    timeout = run_time_limit(spec, ctx)
    t_end = None
    while True:
        now = time.time()
        g = slot.rec.first_event("goal")
        stop = slot.rec.first_event("stop")
        if g is not None and now - g > 0.5:
            t_end = g + 0.5
            break
        if stop is not None and now - stop > 0.5:
            t_end = stop + 0.5
            break
        if now - t_start > timeout:
            t_end = t_start + timeout
            notes.append(f"timeout after {timeout:.0f} s")
            break
        time.sleep(0.1)
    slot.rec.active = False
    for n in reversed(SERVICES_PER_RUN):
        slot.stack.stop(n)
    rec = slot.rec.to_record(spec, t_start, t_end, goal, mission_id, notes)
    out = run_metrics(rec, settings.sim.perception_threshold_nm, settings.controller.goal_tolerance_m,
                      pedestrian_kw={"body_radius_m": settings.walker.body_radius_m,
                                     "body_offset_m": settings.walker.body_offset_m})  # fmt: skip
    out["mission_via"] = via
    timing["person_start_s"] = round(t_start - t_launch, 2)
    out["timing"] = timing
    ctx["records"][spec.label] = rec
    return out


def run_stack(specs: list[RunSpec], ctx: dict[str, Any], *, parallel: int = 2, no_api: bool = False, verbose: bool = False,
              say: Callable[[str], None] = say_stderr) -> Results | None:  # fmt: skip
    """Every run through the real stack: one router (and the API, unless ``no_api``), ``parallel`` robot
    slots taking runs from a queue; ``verbose`` streams the services' logs to stderr. None if the stack
    did not start (the reason is said)."""
    from services.launcher import LaunchError, Stack, free_port

    out = ctx["out"]
    t0 = time.monotonic()
    n_slots = max(1, min(parallel, len(specs)))
    robots = [f"walker{i + 1}" for i in range(n_slots)]
    stream = sys.stderr if verbose else None
    token = secrets.token_hex(12)
    base_env = {"HUMANAV_LOG_LEVEL": "WARNING" if not verbose else "INFO"}
    main = Stack(env=base_env, log_dir=out / "logs", stream=stream)
    (out / "logs").mkdir(parents=True, exist_ok=True)
    slots: list[Slot] = []
    results: Results = []
    threads: list[threading.Thread] = []
    stopping = threading.Event()
    try:
        main.start_router()
        main.wait_alive(["router"], timeout=30)
        if not no_api:
            import shutil

            shutil.rmtree(out / "api-data", ignore_errors=True)  # a fresh registry: the bundled maps as shipped now
            port = free_port()
            api_env = {"HUMANAV_API__PORT": str(port), "HUMANAV_API__TOKEN": token,
                       "HUMANAV_API__DATA_DIR": str((out / "api-data").resolve()),
                       "HUMANAV_API__ROBOTS": json.dumps(robots), "HUMANAV_API__POSE_MAX_AGE_S": "0"}  # fmt: skip
            main.start_service("api", extra_env=api_env)
            ctx.update(api_port=port, api_token=token)
        ctrls = list(dict.fromkeys(sp.controller for sp in specs))
        for i, rid in enumerate(robots):
            slot = Slot(rid, main.port, out / "logs", stream, base_env)
            slot.preferred = ctrls[i % len(ctrls)]
            slot.open()
            slots.append(slot)
            slot.stack.start_service("classifier")
        for slot in slots:
            try:
                slot.stack.wait_alive(["classifier"], timeout=90)
            except LaunchError as exc:
                ctx.setdefault("global_notes", []).append(f"{slot.robot_id}: classifier not running: {str(exc)[-300:]}")
                say(f"demo: warning: classifier not running for {slot.robot_id}: {str(exc)[-300:]}")
        if ctx.get("api_port"):
            main.wait_alive(["api"], timeout=90)
            from shared.maps.loading import BUNDLED

            for m in dict.fromkeys(sp.map for sp in specs):
                if m not in BUNDLED:  # a map file: uploaded and its behavioural map built, as a user would
                    map_id, why = register_map(ctx["api_port"], token, m, ctx["maps"][m])
                    ctx.setdefault("api_maps", {})[m] = map_id
                    if why is not None:
                        ctx.setdefault("global_notes", []).append(why)
                        say(f"demo: warning: {why}; its runs send their missions on the bus")
        say(f"demo: {len(specs)} runs in {n_slots} slot(s); stack up after {time.monotonic() - t0:.1f} s")
        queue = list(specs)
        qlock = threading.Lock()

        def worker(slot: Slot) -> None:
            while True:
                with qlock:
                    if not queue or stopping.is_set():
                        return
                    law = slot.env.get("controller", {}).get("HUMANAV_CONTROLLER__LAW")
                    mine = [i for i, q in enumerate(queue) if q.controller == (law or slot.preferred)]
                    spec = queue.pop(mine[0] if mine else 0)
                t = time.monotonic()
                try:
                    r = run_one(slot, spec, ctx)
                except Exception as exc:  # noqa: BLE001 - one failed run does not stop the others
                    r = failed_run(spec, exc)
                r["robot_id"] = slot.robot_id
                with qlock:
                    results.append((spec.index, r))
                say(progress_line(spec, r, time.monotonic() - t))

        threads += [threading.Thread(target=worker, args=(s,), daemon=True) for s in slots]
        for th in threads:
            th.start()
        for th in threads:
            while th.is_alive():  # in slices: a signal that lands on another thread still reaches the main one
                th.join(0.2)
    except LaunchError as exc:
        say(f"demo: {exc}")
        return None
    finally:
        stopping.set()  # (interrupted: SIGTERM or Ctrl-C) the slots take no new run; their stacks start nothing more
        for s in slots:
            s.close()
        main.close()
        for th in threads:  # a run in progress fails fast once its stack is down: no thread is left using a bus
            th.join(10.0)  # session while the interpreter shuts down
    return results
