"""``humanav demo``: the scenario runner — every profile × controller through the real stack.

For each run the real processes run on one loopback router: the motor bridge with the
``sim`` driver (the scenario in ``HUMANAV_SIM__SCENARIO``), the localiser (initial pose =
the scenario's start), the reconstructor, the classifier and the controller
(``HUMANAV_CONTROLLER__LAW``). The destination is sent as a user would: ``POST
/robots/<id>/destination`` to the API when services/api exists, else the Mission built by
``shared.bmap.route_reference`` is published on the bus (and, when neither a route reference
nor a behavioural map is available, a route-only mission: the controller then uses the
route's own geometry, noted in the run).

Runs are executed in ``--parallel`` slots (robots ``walker1``, ``walker2`` … on the same
router, each with its own services), so ``make demo`` stays within ~3 minutes. The
classifier (and the API) stay up; the motor bridge, localiser, reconstructor and
controller are restarted with the run's environment.

Output (``--out``, default ``demo-out/``): ``metrics.json`` (runs + summary), the table on
stdout, ``trajectories_<map>.png`` (every run over the behavioural map), ``torque_<map>.png``
and ``confidence_<map>.png`` (traces over time), ``runs/*.npz`` (raw series) and ``logs/``.
With ``--json`` the last stdout line is ``{"runs": [...], "summary": {...}}``.
"""

from __future__ import annotations

import argparse
import json
import math
import secrets
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

DEFAULT_PROFILES = ("diligent", "alternative", "rough", "deviating", "forcing")
DEFAULT_CONTROLLERS = ("behavioural", "baseline")
MAX_PEOPLE = 50
SERVICES_PER_RUN = ("localiser", "motor-bridge")  # restarted with each run's scenario
SERVICES_PER_SLOT = ("reconstructor", "controller")  # kept up (reset by the new mission); controller restarted on a law change


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demo",
        help="run every person profile × controller through the whole stack in simulation; metrics + plots",
        description="Scenario runner: simulated people push the walker through the real stack (router + services, "
        "sim motor driver). Writes metrics.json, plots and a summary table.",
    )
    p.add_argument("--map", default="cross", help="bundled map name or map file (default: cross); comma-separated for several")
    p.add_argument("--profiles", default=None,
                   help=f"comma-separated person profiles (default: {','.join(DEFAULT_PROFILES)}, plus the map's extra "
                   "demo profiles, e.g. reckless on povo2Atrium)")
    p.add_argument("--controllers", default=",".join(DEFAULT_CONTROLLERS), help="comma-separated: behavioural, baseline")
    p.add_argument("--out", default="demo-out", help="output directory (default: demo-out/)")
    p.add_argument("--timeout", type=float, default=None, help="seconds per run before giving up (default sim.mission_timeout_s)")
    p.add_argument("--parallel", type=int, default=2, help="runs executed at the same time (robots on one router; default 2)")
    p.add_argument("--seed", type=int, default=0, help="person seed: noise, and the alternative person's own roadmap")
    p.add_argument("--people", type=int, default=1,
                   help="people per profile (seeds --seed … --seed+N−1); the summary pools them, the plots show the first")
    p.add_argument("--start", default=None, help="override the start pose 'x,y,theta'")
    p.add_argument("--goal", default=None, help="override the goal: 'x,y' or a place name")
    p.add_argument("--wrong-goal", default=None, help="override the wrong exit: 'x,y' or a place name")
    p.add_argument("--no-api", action="store_true", help="publish the mission on the bus instead of POSTing to the API")
    p.add_argument("--in-process", action="store_true",
                   help="run every scenario in this process without the bus (services/in_process.py: ground-truth pose; "
                   "for quick parameter studies — the real stack's numbers are the ones of record)")
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--verbose", action="store_true", help="stream the services' logs to stderr")
    p.add_argument("--json", action="store_true", help="print the runs and summary as JSON (last stdout line)")
    p.set_defaults(func=cmd_demo)


# ---------------------------------------------------------------------- helpers
def _point(s: str | None) -> Any:
    if s is None:
        return None
    parts = s.split(",")
    try:
        return [float(v) for v in parts]
    except ValueError:
        return s


def _say(args: argparse.Namespace, msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


@dataclass
class RunSpec:
    map: str
    profile: str
    controller: str
    scenario: dict[str, Any]
    index: int = 0
    person: int = 0  # k of ``--people``: scenario seed = --seed + k

    @property
    def label(self) -> str:
        base = f"{self.map}/{self.profile}/{self.controller}"
        return base if self.person == 0 else f"{base}/p{self.person}"


@dataclass
class Recorder:
    """Everything one robot's run publishes, stamped with wall time (thread-safe appends)."""

    torque: list[tuple[float, float, float]] = field(default_factory=list)
    truth: list[tuple[float, int, float, float, float]] = field(default_factory=list)
    poses: list[tuple[float, int, float, float]] = field(default_factory=list)
    diag: list[tuple[float, str, float, float, bool, str | None]] = field(default_factory=list)
    events: list[tuple[float, str, str]] = field(default_factory=list)
    missions: list[Any] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)
    active: bool = False

    def reset(self) -> None:
        with self.lock:
            for name in ("torque", "truth", "poses", "diag", "events", "missions"):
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
                    add(name, tuple(d[f] for f in fields))
                except Exception:  # noqa: BLE001 - a malformed sample is not recorded
                    return

            bus.session.declare_subscriber(key, on_sample)

        raw(k.motor_state, "torque", ("stamp_s", "applied_left_nm", "applied_right_nm"))
        raw(k.sim_person, "truth", ("stamp_s", "seq", "x_m", "y_m", "theta_rad"))
        raw(k.pose, "poses", ("stamp_s", "odom_seq", "x_m", "y_m"))
        raw(k.controller_diag, "diag", ("stamp_s", "mode", "lambda", "epsilon", "in_danger_zone", "mission_id"))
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
            mission = next((m for m in reversed(self.missions) if mission_id is None or m.mission_id == mission_id), None)
        route = np.column_stack([mission.route_x_m, mission.route_y_m]) if mission is not None else np.zeros((0, 2))
        return RunRecord(map=spec.map, profile=spec.profile, controller=spec.controller, person=spec.person, torque=torque,
                         truth=np.array(truth_rows, float).reshape(-1, 4), loc_err=np.array(errs, float).reshape(-1, 2),
                         diag=diag, route=route, goal=goal, events=events, duration_s=t_end - t0, notes=notes)  # fmt: skip


# ---------------------------------------------------------------------- missions
def _bus_mission(fmap: Any, map_name: str, start: tuple[float, float], goal: Any, mission_id: str, robot_id: str,
                 notes: list[str]) -> Any:
    """The Mission a user's destination would produce, built here (no API)."""
    try:
        from shared.bmap.artefact import BehaviouralMap, default_bmap_path
        from shared.bmap.route_reference import route_reference

        bmap = BehaviouralMap.load(default_bmap_path(map_name))
        rr = route_reference(bmap, fmap, start, goal)
        try:
            return rr.to_mission(mission_id, robot_id)
        except TypeError:
            return rr.to_mission(mission_id).model_copy(update={"robot_id": robot_id})
    except Exception as exc:  # noqa: BLE001 - fall back to a route-only mission, noted
        notes.append(f"route-only mission (no behavioural-map route reference: {type(exc).__name__}: {str(exc)[:120]})")
    from shared.bus.messages import Mission
    from shared.planning.paths import plan_path
    from shared.sim.scenario import resolve_point

    g = resolve_point(fmap, goal)
    p = plan_path(fmap, start, g)
    f = [float(v) for v in p.x], [float(v) for v in p.y], [float(v) for v in p.theta], [float(v) for v in p.kappa]
    minx, miny, _, _ = fmap.bounds
    return Mission(robot_id=robot_id, mission_id=mission_id, map_hash=fmap.content_hash(), goal_x_m=g[0], goal_y_m=g[1],
                   cell_m=1.0, origin_x_m=float(minx), origin_y_m=float(miny), route_x_m=f[0], route_y_m=f[1],
                   route_theta_rad=f[2], route_kappa_1pm=f[3], cells=[],
                   danger_zones=[[list(pt) for pt in d.ring] for d in fmap.danger_zones])  # fmt: skip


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


# ---------------------------------------------------------------------- the runner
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
        from shared.bus.session import open_bus
        from shared.bus.keys import Keys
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
            self.stack.stop_all()


def controller_overrides(controller: str) -> dict[str, str]:
    """The controller settings of a run with this law (the real stack's env and --in-process)."""
    out = {"law": controller}
    if controller == "baseline":  # it does not use the classifier: without a fresh confidence it still steers (λ = 1)
        out["safe_behaviour"] = "max_lambda"
    return out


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
    from services import registry
    from services.launcher import LaunchError
    from shared.sim.metrics import run_metrics
    from shared.sim.scenario import resolve_point

    settings, fmap = ctx["settings"], ctx["maps"][spec.map]
    notes: list[str] = []
    env = _run_env(spec, settings)
    per_run = [n for n in SERVICES_PER_RUN if registry.get(n).exists()]
    per_slot = [n for n in SERVICES_PER_SLOT if registry.get(n).exists()]
    missing = [n for n in (*SERVICES_PER_RUN, *SERVICES_PER_SLOT) if n not in per_run + per_slot]
    if missing:
        notes.append(f"services not available: {', '.join(missing)}")
    for n in ("motor-bridge", "localiser"):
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
        mission_id, via = _post_destination(ctx["api_port"], ctx["api_token"], slot.robot_id, spec.map, sc["goal"])
        if mission_id is None:
            notes.append(via)
    if mission_id is None:
        mission_id = f"demo-{spec.index}-{secrets.token_hex(3)}"
        m = _bus_mission(fmap, spec.map, (float(sc["start"][0]), float(sc["start"][1])), sc["goal"], mission_id,
                         slot.robot_id, notes)  # fmt: skip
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
    timeout = ctx["timeout"]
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
    for n in ("motor-bridge", "localiser"):
        slot.stack.stop(n)
    rec = slot.rec.to_record(spec, t_start, t_end, goal, mission_id, notes)
    out = run_metrics(rec, settings.sim.perception_threshold_nm)
    out["mission_via"] = via
    timing["person_start_s"] = round(t_start - t_launch, 2)
    out["timing"] = timing
    ctx["records"][spec.label] = rec
    return out


def _plan_specs(args: argparse.Namespace, settings: Any) -> list[RunSpec]:
    from shared.sim.people import load_profiles
    from shared.sim.scenario import DEMO_EXTRA_PROFILES, DEMO_SCENARIOS

    chosen = [p.strip() for p in args.profiles.split(",") if p.strip()] if args.profiles else None
    profiles = chosen or list(DEFAULT_PROFILES)
    controllers = [c.strip() for c in args.controllers.split(",") if c.strip()]
    known = load_profiles(settings)
    from services.cli import CLIError

    for p in profiles:
        if p not in known:
            raise CLIError(f"unknown profile {p!r}; known: {', '.join(sorted(known))} (add one in settings.sim.profiles)")
    for c in controllers:
        if c not in DEFAULT_CONTROLLERS:
            raise CLIError(f"unknown controller {c!r}; choose from {', '.join(DEFAULT_CONTROLLERS)}")
    people = int(args.people)
    if not 1 <= people <= MAX_PEOPLE:
        raise CLIError(f"--people must be 1 … {MAX_PEOPLE}, got {people}")
    specs = []
    for map_name in [m.strip() for m in args.map.split(",") if m.strip()]:
        base = dict(DEMO_SCENARIOS.get(map_name, {}))
        extra = [p for p in DEMO_EXTRA_PROFILES.get(map_name, []) if chosen is None and p not in profiles]
        for k, v in (("start", _point(args.start)), ("goal", _point(args.goal)), ("wrong_goal", _point(args.wrong_goal))):
            if v is not None:
                base[k] = v
        if "start" not in base or "goal" not in base:
            raise CLIError(f"map {map_name!r} has no demo scenario: give --start x,y,theta and --goal")
        for p in extra:
            if p not in known:
                raise CLIError(f"map {map_name!r}: demo profile {p!r} is not defined; known: {', '.join(sorted(known))}")
        for k in range(people):
            for prof in profiles + extra:
                for ctrl in controllers:
                    sc = {"map": map_name, "profile": prof, "seed": args.seed + k, "start_delay_s": 0.5, **base}
                    specs.append(RunSpec(map_name, prof, ctrl, sc, index=len(specs), person=k))
    return specs


def _failed(spec: RunSpec, exc: Exception) -> dict[str, Any]:
    return {"map": spec.map, "profile": spec.profile, "controller": spec.controller, "error": f"{type(exc).__name__}: {exc}"}


def _progress(args: argparse.Namespace, spec: RunSpec, r: dict[str, Any], seconds: float) -> None:
    if "error" in r:
        _say(args, f"  {spec.label}: error: {r['error'][:300]}")
        return
    loc = f", loc {r['localisation_rms_m']}" if r.get("localisation_rms_m") is not None else ""
    _say(args, f"  {spec.label}: goal {'yes' if r['goal_reached'] else 'no'}, interv {r['intervention_fraction']}, "
               f"diseng {r['disengagements']}, coll {r['collisions']}{loc} ({seconds:.1f} s)")  # fmt: skip


Results = list[tuple[int, dict[str, Any]]]  # (RunSpec.index, run metrics or {"error": …})


def _run_in_process(args: argparse.Namespace, specs: list[RunSpec], ctx: dict[str, Any]) -> Results:
    """Every run in this process, one after another (services/in_process.py)."""
    from services.in_process import run_in_process

    _say(args, f"demo: {len(specs)} runs in this process (no bus, ground-truth pose)")
    results: Results = []
    for spec in specs:
        t = time.monotonic()
        try:
            r = run_in_process(spec, ctx)
        except Exception as exc:  # noqa: BLE001 - one failed run does not stop the others
            r = _failed(spec, exc)
        results.append((spec.index, r))
        _progress(args, spec, r, time.monotonic() - t)
    return results


def _run_stack(args: argparse.Namespace, specs: list[RunSpec], ctx: dict[str, Any]) -> Results | None:
    """Every run through the real stack: one router (and the API), ``--parallel`` robot slots
    taking runs from a queue. None if the stack did not start (the reason is said)."""
    from services import registry
    from services.launcher import LaunchError, Stack, free_port

    out = ctx["out"]
    t0 = time.monotonic()
    n_slots = max(1, min(args.parallel, len(specs)))
    robots = [f"walker{i + 1}" for i in range(n_slots)]
    stream = sys.stderr if args.verbose else None
    token = secrets.token_hex(12)
    base_env = {"HUMANAV_LOG_LEVEL": "WARNING" if not args.verbose else "INFO"}
    main = Stack(env=base_env, log_dir=out / "logs", stream=stream)
    (out / "logs").mkdir(parents=True, exist_ok=True)
    slots: list[Slot] = []
    results: Results = []
    try:
        main.start_router()
        main.wait_alive(["router"], timeout=30)
        if registry.get("api").exists() and not args.no_api:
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
            if registry.get("classifier").exists():
                slot.stack.start_service("classifier")
        if registry.get("classifier").exists():
            for slot in slots:
                try:
                    slot.stack.wait_alive(["classifier"], timeout=90)
                except LaunchError as exc:
                    ctx.setdefault("global_notes", []).append(f"{slot.robot_id}: classifier not running: {str(exc)[-300:]}")
                    _say(args, f"demo: warning: classifier not running for {slot.robot_id}: {str(exc)[-300:]}")
        if ctx.get("api_port"):
            main.wait_alive(["api"], timeout=90)
        _say(args, f"demo: {len(specs)} runs in {n_slots} slot(s); stack up after {time.monotonic() - t0:.1f} s")
        queue = list(specs)
        qlock = threading.Lock()

        def worker(slot: Slot) -> None:
            while True:
                with qlock:
                    if not queue:
                        return
                    law = slot.env.get("controller", {}).get("HUMANAV_CONTROLLER__LAW")
                    mine = [i for i, q in enumerate(queue) if q.controller == (law or slot.preferred)]
                    spec = queue.pop(mine[0] if mine else 0)
                t = time.monotonic()
                try:
                    r = run_one(slot, spec, ctx)
                except Exception as exc:  # noqa: BLE001 - one failed run does not stop the others
                    r = _failed(spec, exc)
                r["robot_id"] = slot.robot_id
                with qlock:
                    results.append((spec.index, r))
                _progress(args, spec, r, time.monotonic() - t)

        threads = [threading.Thread(target=worker, args=(s,), daemon=True) for s in slots]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
    except LaunchError as exc:
        _say(args, f"demo: {exc}")
        return None
    finally:
        for s in slots:
            s.close()
        main.stop_all()
    return results


def cmd_demo(args: argparse.Namespace) -> int:
    from services.cli import CLIError
    from shared.maps.loading import load_map
    from shared.sim.metrics import summary, table
    from shared.settings import get_settings

    settings = get_settings()
    specs = _plan_specs(args, settings)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    maps = {}
    for s in specs:
        if s.map not in maps:
            try:
                maps[s.map] = load_map(s.map)
            except Exception as exc:  # noqa: BLE001
                raise CLIError(f"cannot load map {s.map!r}: {exc}") from None
    ctx: dict[str, Any] = {"settings": settings, "maps": maps, "records": {}, "no_api": args.no_api, "out": out,
                           "timeout": args.timeout or settings.sim.mission_timeout_s}  # fmt: skip
    t0 = time.monotonic()
    results = _run_in_process(args, specs, ctx) if args.in_process else _run_stack(args, specs, ctx)
    if results is None:
        return 1
    runs = [r for _, r in sorted(results, key=lambda x: x[0])]
    good = [r for r in runs if "error" not in r]
    summ: dict[str, Any] = {}
    by_map: dict[str, Any] = {}
    if good:
        summ = summary(good)
        for m in maps:
            rs = [r for r in good if r["map"] == m]
            if rs and len(maps) > 1:
                by_map[m] = summary(rs)
        if by_map:
            summ["by_map"] = by_map
    summ["runs_failed"] = len(runs) - len(good)
    if ctx.get("global_notes"):
        summ["notes"] = ctx["global_notes"]
    summ["wall_s"] = round(time.monotonic() - t0, 1)
    summ["perception_threshold_nm"] = settings.sim.perception_threshold_nm
    result = {"runs": runs, "summary": summ}
    (out / "metrics.json").write_text(json.dumps(result, indent=2))
    _save_records(out, ctx["records"])
    if not args.no_plots and ctx["records"]:
        _plot_all(out, ctx["records"], maps)
    print(table(good) if good else "no successful run")
    for r in runs:
        if "error" in r:
            print(f"FAILED {r['map']}/{r['profile']}/{r['controller']}: {r['error'][:500]}")
    print(json.dumps({k: v for k, v in summ.items() if k != "by_map"}, indent=None if args.json else 2))
    if args.json:
        print(json.dumps(result))
    return 0 if good and len(good) == len(runs) else 1


def _save_records(out: Path, records: dict[str, Any]) -> None:
    import numpy as np

    d = out / "runs"
    d.mkdir(exist_ok=True)
    for label, rec in records.items():
        np.savez_compressed(d / (label.replace("/", "_") + ".npz"), torque=rec.torque, truth=rec.truth,
                            loc_err=rec.loc_err, diag=rec.diag, route=rec.route)  # fmt: skip


def _plot_all(out: Path, records: dict[str, Any], maps: dict[str, Any]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from shared.maps.plot import plot_map
    from shared.sim.metrics import mode_code

    disengaged = mode_code("disengaged")

    def save(fig: Any, title: str, name: str) -> None:
        fig.suptitle(title)
        fig.tight_layout()
        fig.savefig(out / name, dpi=80)
        plt.close(fig)

    def traces(n: int) -> tuple[Any, Any]:
        """One row per profile over a shared time axis."""
        return plt.subplots(n, 1, figsize=(9, 1.9 * n), squeeze=False, sharex=True)

    for map_name, fmap in maps.items():
        recs = [r for r in records.values() if r.map == map_name and r.person == 0]  # --people: the first person
        if not recs:
            continue
        profiles = list(dict.fromkeys(r.profile for r in recs))
        ctrls = list(dict.fromkeys(r.controller for r in recs))
        run = {(r.controller, r.profile): r for r in recs}
        bmap = None
        try:
            from shared.bmap.artefact import BehaviouralMap, default_bmap_path

            bmap = BehaviouralMap.load(default_bmap_path(map_name))
        except Exception:  # noqa: BLE001 - no shipped behavioural map: the floor map alone
            bmap = None
        # ---- trajectories
        fig, axes = plt.subplots(len(ctrls), len(profiles), figsize=(3.6 * len(profiles), 3.6 * len(ctrls)), squeeze=False)
        for i, c in enumerate(ctrls):
            for j, p in enumerate(profiles):
                ax = axes[i][j]
                r = run.get((c, p))
                drawn = False
                if bmap is not None:
                    try:
                        from shared.bmap.plot import plot_behavioural_map

                        plot_behavioural_map(bmap, fmap, ax)
                        drawn = True
                    except Exception:  # noqa: BLE001
                        drawn = False
                if not drawn:
                    plot_map(fmap, ax, labels=False, markers=False)
                ax.set_title(f"{p} — {c}", fontsize=9)
                if r is None:
                    continue
                if len(r.route):
                    ax.plot(r.route[:, 0], r.route[:, 1], "--", color="tab:green", lw=1.2, label="route")
                if len(r.truth):
                    ax.plot(r.truth[:, 1], r.truth[:, 2], color="tab:red", lw=1.5, label="walker")
                for t, k, _d in r.events:
                    if k == "collision" and len(r.truth):
                        i_t = min(len(r.truth) - 1, int(abs(r.truth[:, 0] - t).argmin()))
                        ax.plot(r.truth[i_t, 1], r.truth[i_t, 2], "kx", ms=8)
                if len(r.diag):
                    dis = r.diag[:, 1] == disengaged
                    if dis.any() and len(r.truth):
                        idx = [int(abs(r.truth[:, 0] - t).argmin()) for t in r.diag[dis, 0]]
                        ax.plot(r.truth[idx, 1], r.truth[idx, 2], ".", color="orange", ms=3, label="disengaged")
                ax.set_xlabel("")
                ax.set_ylabel("")
        axes[0][0].legend(fontsize=7, loc="best")
        save(fig, f"{map_name}: walker trajectories (red) and route (green)", f"trajectories_{map_name}.png")
        # ---- torque traces
        fig, axes = traces(len(profiles))
        for j, p in enumerate(profiles):
            ax = axes[j][0]
            for c, col in zip(ctrls, ("tab:blue", "tab:orange", "tab:green"), strict=False):
                r = run.get((c, p))
                if r is not None and len(r.torque):
                    ax.plot(r.torque[:, 0], (r.torque[:, 1] + r.torque[:, 2]) / 2, color=col, lw=0.9, label=c)
            ax.axhline(0.5, color="grey", lw=0.5, ls=":")
            ax.axhline(-0.5, color="grey", lw=0.5, ls=":")
            ax.set_ylabel(f"{p}\nτ [N·m]", fontsize=8)
            ax.legend(fontsize=7, loc="upper right")
        axes[-1][0].set_xlabel("time since start [s]")
        save(fig, f"{map_name}: mean front-wheel torque (dotted: perception threshold)", f"torque_{map_name}.png")
        # ---- confidence / λ traces (behavioural law)
        fig, axes = traces(len(profiles))
        for j, p in enumerate(profiles):
            ax = axes[j][0]
            r = run.get(("behavioural", p))
            if r is not None and len(r.diag):
                g = r.diag
                ax.plot(g[:, 0], g[:, 3], color="tab:purple", lw=0.9, label="ε (confidence of an accepted behaviour)")
                ax.plot(g[:, 0], g[:, 2], color="tab:gray", lw=0.9, label="λ = 1 − ε")
                dis = g[:, 1] == disengaged
                if dis.any():
                    ax.fill_between(g[:, 0], 0, 1, where=dis, color="orange", alpha=0.25, label="disengaged")
            ax.set_ylim(-0.05, 1.05)
            ax.set_ylabel(p, fontsize=8)
            ax.legend(fontsize=7, loc="upper right")
        axes[-1][0].set_xlabel("time since start [s]")
        save(fig, f"{map_name}: classifier confidence ε of the cell's accepted behaviours (behavioural law)",
             f"confidence_{map_name}.png")
