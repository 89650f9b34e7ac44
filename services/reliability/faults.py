"""Fault injection during a simulated mission (``humanav bench faults``, tests/faults/test_faults.py).

:class:`MissionRun` runs a simulated mission (cross map, ``diligent`` person, west arm → east arm by
default) through the online services and records every MotorState (``bad`` counts any applied torque
that is non-finite or beyond ``motor.torque_limit_nm``; a NaN MotorState cannot even be decoded, so the
harness's own ``rejected.motor/state`` counter is added). :meth:`MissionRun.inject` applies one fault
(``sigkill``, ``sigstop`` for ``hold_s`` then SIGCONT, ``restart`` = SIGTERM + start) to one service and
measures the time from the fault to zero applied torque and from the restart / SIGCONT to guiding again;
:meth:`MissionRun.router_restart` kills the router and restarts it on the same port.
:func:`run_fault_matrix` is the whole bench: every fault on every service, repeated controller trials, a
router restart, summarised by :func:`fault_summary`.
"""

from __future__ import annotations

import json
import math
import signal
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from services.reliability.common import ONLINE, ReliabilityError
from shared.bus.keys import Keys

FAULTS = ("sigstop", "sigkill", "restart")
# restarted for each mission segment: the online services but the classifier (slow to load, kept up)
PER_RUN: tuple[str, ...] = tuple(n for n in ONLINE if n != "classifier")
# the matrix's order: the controller first, the motor bridge (whose fault stops the simulated walker) last
FAULT_ORDER: tuple[str, ...] = tuple(sorted(ONLINE, key=lambda n: (n != "controller", n == "motor-bridge")))

DEFAULT_MAP = "cross"
DEFAULT_START = (2.0, 10.0, 0.0)  # cross map, west arm, heading east
DEFAULT_GOAL = (18.0, 10.0)  # east arm

# the documented effect of a fault in each service (README "Reliability")
EXPECTED_EFFECT = {
    "controller": "no commands / liveliness lost → bridge watchdog or liveliness → zero torque ≤ 100 ms",
    "localiser": "no poses → controller computes nothing new → bridge watchdog zero (≈ motor.watchdog_s); "
    "the controller's tick then publishes degraded zero commands",
    "reconstructor": "no windows → no confidence → controller degraded after confidence_timeout_s → zero torque",
    "classifier": "no confidence → controller degraded after confidence_timeout_s → zero torque",
    "motor-bridge": "the actuators are the bridge's: a dead or stopped bridge applies nothing new "
    "(the simulated walker stops with it); a real driver must have a hardware watchdog",
}


# ====================================================================== recording
class Track:
    """Thread-safe append-only rows with blocking search."""

    def __init__(self) -> None:
        self.rows: list[tuple[Any, ...]] = []
        self._cv = threading.Condition()

    def add(self, row: tuple[Any, ...]) -> None:
        with self._cv:
            self.rows.append(row)
            self._cv.notify_all()

    def __len__(self) -> int:
        with self._cv:
            return len(self.rows)

    def snapshot(self, since: int = 0) -> list[tuple[Any, ...]]:
        with self._cv:
            return self.rows[since:]

    def wait(self, pred: Callable[[tuple[Any, ...]], bool], timeout: float, since: int = 0) -> tuple[Any, ...] | None:
        deadline = time.monotonic() + timeout
        i = since
        with self._cv:
            while True:
                while i < len(self.rows):
                    r = self.rows[i]
                    i += 1
                    if pred(r):
                        return r
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cv.wait(min(left, 0.2))


@dataclass
class FaultResult:
    service: str
    fault: str
    zero_torque_ms: float | None
    recover_s: float | None
    startup_s: float | None = None  # spawn → liveliness token (respawned processes)
    alive_to_guiding_s: float | None = None
    held_zero: bool | None = None  # torque stayed zero from the first zero until the restart / SIGCONT
    note: str = ""

    def to_dict(self) -> dict[str, Any]:
        r = lambda v, n: None if v is None else round(v, n)  # noqa: E731
        return {"service": self.service, "fault": self.fault, "zero_torque_ms": r(self.zero_torque_ms, 1),
                "recover_s": r(self.recover_s, 3), "startup_s": r(self.startup_s, 3),
                "alive_to_guiding_s": r(self.alive_to_guiding_s, 3), "held_zero": self.held_zero, "note": self.note}  # fmt: skip


class MissionRun:
    """A simulated mission through the online services (:data:`ONLINE`), with fault injection.

    The classifier stays up; the other four are (re)started for each *segment* (a fresh
    scenario from the start pose) whenever the walker runs out of corridor. After a fault the
    bench restarts a process with what a real deployment would give it: the localiser gets the
    last published pose as its initial pose (the cross map has no floor markers to
    relocalise from), the motor bridge's simulated walker resumes at the last ground-truth
    pose, and the current mission is re-published once a restarted controller is alive (the
    API's job in a deployment).
    """

    def __init__(
        self,
        h: Any,
        *,
        map_name: str = DEFAULT_MAP,
        start: Sequence[float] = DEFAULT_START,
        goal: Sequence[float] = DEFAULT_GOAL,
        profile: str = "diligent",
        seed: int = 0,
        start_delay_s: float = 1.5,
        env: Mapping[str, str] | None = None,
        log: Callable[[str], None] | None = None,
    ) -> None:
        from shared.bus.messages import ControllerDiagnostics, Mission, MotorState, PersonState, Pose, SimEvent
        from shared.settings import get_settings

        self.h = h
        self.keys: Keys = h.keys
        self.map_name = map_name
        self.start = [float(v) for v in start]
        self.goal = [float(v) for v in goal]
        self.profile = profile
        self.seed = seed
        self.start_delay_s = start_delay_s
        self.extra_env = dict(env or {})
        self.log = log or (lambda s: None)
        self.limit = get_settings().motor.torque_limit_nm
        self.motor = Track()  # (stamp_s, seq, tl, tr, state)
        self.events = Track()  # (stamp_s, kind, detail)
        self.diag_mission: str | None = None
        self.diag_mode = ""
        self.last_pose: Any = None
        self.last_truth: Any = None
        self.bad = 0
        self.bad_examples: list[str] = []
        self.states_seen = 0
        self.segments = 0
        self.mission: Any = None
        self.scenario: dict[str, Any] = {}
        self.results: list[FaultResult] = []
        self._lock = threading.Lock()
        bus = h.bus
        k = self.keys
        bus.subscribe(k.motor_state, MotorState, self._on_state)
        bus.subscribe(k.sim_event, SimEvent, lambda m: self.events.add((m.stamp_s, m.kind, m.detail)))
        bus.subscribe(k.controller_diag, ControllerDiagnostics, self._on_diag)
        bus.subscribe(k.pose, Pose, lambda m: setattr(self, "last_pose", m))
        bus.subscribe(k.sim_person, PersonState, lambda m: setattr(self, "last_truth", m))
        self.mission_pub = bus.publisher(k.mission, Mission, drop=False)

    # ------------------------------------------------------------------ recording
    def _on_state(self, m: Any) -> None:
        tl, tr = m.applied_left_nm, m.applied_right_nm
        self.states_seen += 1
        if not (math.isfinite(tl) and math.isfinite(tr)) or max(abs(tl), abs(tr)) > self.limit + 1e-9:
            self.bad += 1
            if len(self.bad_examples) < 5:
                self.bad_examples.append(f"seq {m.seq}: applied ({tl}, {tr}) state {m.state}")
        self.motor.add((m.stamp_s, m.seq, tl, tr, m.state))

    def _on_diag(self, d: Any) -> None:
        self.diag_mission, self.diag_mode = d.mission_id, d.mode

    def bad_commands_applied(self, fuzzed_motor_states: int = 0) -> int:
        """Applied torques out of limits or non-finite, plus MotorStates that could not even be decoded
        (less the ``fuzzed_motor_states`` malformed ones a fuzzer published on ``motor/state`` itself)."""
        undecodable = self.h.bus.counters.get(f"rejected.{self.keys.motor_state.split('/', 2)[2]}")
        return self.bad + max(0, undecodable - fuzzed_motor_states)

    # ------------------------------------------------------------------ processes
    def env_for(self, name: str) -> dict[str, str]:
        env = {"HUMANAV_MAPS__ACTIVE": self.map_name, "HUMANAV_MOTOR__DRIVER": "sim", "HUMANAV_CONTROLLER__TRIGGER": "pose"}
        if self.scenario:
            env["HUMANAV_SIM__SCENARIO"] = json.dumps(self.scenario)
            env["HUMANAV_LOCALISER__INITIAL_POSE"] = json.dumps([float(v) for v in self.scenario["start"]])
        env.update(self.extra_env)
        return env

    def _respawn_env(self, name: str) -> dict[str, str]:
        env = self.env_for(name)
        if name == "localiser" and self.last_pose is not None:
            p = self.last_pose
            env["HUMANAV_LOCALISER__INITIAL_POSE"] = json.dumps([p.x_m, p.y_m, p.theta_rad])
        if name == "motor-bridge" and self.last_truth is not None:
            t = self.last_truth
            sc = {**self.scenario, "start": [t.x_m, t.y_m, t.theta_rad], "start_delay_s": 0.0}
            env["HUMANAV_SIM__SCENARIO"] = json.dumps(sc)
        return env

    def spawn(self, name: str, env: Mapping[str, str] | None = None) -> None:
        self.h.stack.start_service(name, extra_env=env if env is not None else self.env_for(name))

    def wait_alive(self, names: Iterable[str], timeout: float = 90.0) -> None:
        self.h.stack.wait_alive(list(names), timeout=timeout)

    def open(self) -> MissionRun:
        """Start the classifier, then the first segment."""
        if "classifier" not in self.h.stack.children:
            self.spawn("classifier", self.env_for("classifier"))
            self.wait_alive(["classifier"], timeout=120)
        self.new_segment()
        return self

    def publish_mission(self, timeout: float = 10.0) -> None:
        """Publish the current mission until the controller's diagnostics name it."""
        assert self.mission is not None
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.mission_pub.put(self.mission.model_copy(update={"stamp_s": time.time()}))
            t = time.monotonic()
            while time.monotonic() - t < 0.5:
                if self.diag_mission == self.mission.mission_id:
                    return
                time.sleep(0.02)
        raise ReliabilityError(f"the controller never took mission {self.mission.mission_id}")

    def new_segment(self) -> None:
        """(Re)start the per-run services with a fresh scenario from the start pose and send the mission."""
        from shared.guidance.missions import bench_mission
        from shared.maps.loading import load_map

        for n in reversed(PER_RUN):
            self.h.stack.stop(n)
        self.segments += 1
        self.scenario = {"map": self.map_name, "start": self.start, "goal": self.goal, "profile": self.profile,
                         "seed": self.seed + self.segments, "start_delay_s": self.start_delay_s}  # fmt: skip
        self.last_pose = self.last_truth = None
        for n in PER_RUN:
            self.spawn(n)
        self.wait_alive(PER_RUN, timeout=90)
        deadline = time.monotonic() + 20
        while self.last_pose is None:
            if time.monotonic() > deadline:
                raise ReliabilityError("no pose within 20 s of the segment start")
            time.sleep(0.05)
        # the behavioural-map route as the API would send it, else the route alone (the reason logged)
        self.mission, fallback = bench_mission(load_map(self.map_name), self.start[:2], self.goal[:2],
                                               mission_id=f"rel-{self.segments}", robot_id=self.keys.robot_id,
                                               theta0=self.start[2] if len(self.start) > 2 else 0.0)  # fmt: skip
        if fallback:
            self.log(f"no behavioural-map route ({fallback}); route-only mission")
        self.publish_mission()
        self.log(f"segment {self.segments}: mission {self.mission.mission_id} sent")

    def remaining_m(self) -> float:
        t = self.last_truth
        if t is None:
            return math.inf
        return math.hypot(t.x_m - self.goal[0], t.y_m - self.goal[1])

    def ensure_runway(self, metres: float) -> None:
        if self.remaining_m() < metres:
            self.new_segment()

    # ------------------------------------------------------------------ conditions
    @staticmethod
    def _guiding(r: tuple[Any, ...]) -> bool:
        return r[4] == "ok" and (r[2] != 0.0 or r[3] != 0.0)

    def wait_guiding(self, t0: float, timeout: float = 20.0) -> float | None:
        """Stamp of the first MotorState at or after wall time ``t0`` applying guidance torque (state ok, τ ≠ 0)."""
        r = self.motor.wait(lambda r: r[0] >= t0 and self._guiding(r), timeout, since=self._index_at(t0))
        return None if r is None else float(r[0])

    def wait_zero(self, t0: float, timeout: float = 5.0) -> float | None:
        r = self.motor.wait(lambda r: r[0] >= t0 and r[2] == 0.0 and r[3] == 0.0, timeout, since=self._index_at(t0))
        return None if r is None else float(r[0])

    def _index_at(self, t0: float) -> int:
        rows = self.motor.snapshot()
        i = len(rows)
        while i > 0 and rows[i - 1][0] >= t0 - 1.0:
            i -= 1
        return i

    def held_zero(self, t_zero: float, t_end: float) -> bool:
        return not any(t_zero <= r[0] < t_end and self._guiding(r) for r in self.motor.snapshot(self._index_at(t_zero)))

    def goal_reached(self) -> bool:
        return any(r[1] == "goal" for r in self.events.snapshot())

    def prepare(self, runway_m: float = 5.0) -> None:
        """Make sure the walker is being guided with enough corridor left."""
        self.ensure_runway(runway_m)
        if self.wait_guiding(time.time() - 0.05, timeout=20) is None:
            self.log("not guiding: new segment")
            self.new_segment()
            if self.wait_guiding(time.time(), timeout=30) is None:
                raise ReliabilityError("the controller is not guiding (no non-zero torque in state ok)")

    # ------------------------------------------------------------------ faults
    def inject(self, service: str, fault: str, *, hold_s: float = 2.0, kill_hold_s: float = 0.5,
               runway_m: float = 5.0) -> FaultResult:  # fmt: skip
        """One fault on one service during guidance; see the module docstring."""
        if fault not in FAULTS:
            raise ValueError(f"unknown fault {fault!r}; known: {', '.join(FAULTS)}")
        stack = self.h.stack
        self.prepare(runway_m)
        bridge = service == "motor-bridge"
        t_fault = time.time()
        if fault == "sigstop":
            stack.signal(service, signal.SIGSTOP)
        elif fault == "sigkill":
            stack.signal(service, signal.SIGKILL)
        else:
            stack.stop(service)  # graceful: SIGTERM, wait for the exit
        t_zero = None if bridge else self.wait_zero(t_fault, timeout=max(5.0, hold_s + 1))
        zero_ms = None if t_zero is None else (t_zero - t_fault) * 1000.0
        startup = None
        t_alive = None
        if fault == "sigstop":
            time.sleep(max(0.0, t_fault + hold_s - time.time()))
            t_rec = time.time()
            stack.signal(service, signal.SIGCONT)
        else:
            if fault == "sigkill":
                time.sleep(max(0.0, t_fault + kill_hold_s - time.time()))
                stack.stop(service)  # reap the killed process
            t_rec = time.time()
            self.spawn(service, self._respawn_env(service))
            self.wait_alive([service], timeout=120)
            t_alive = time.time()
            startup = t_alive - t_rec
            if service == "controller":
                self.publish_mission()
        held = None if t_zero is None else self.held_zero(t_zero, t_rec)
        t_guide = self.wait_guiding(t_rec, timeout=30)
        recover = None if t_guide is None else t_guide - t_rec
        note = ""
        if bridge:
            first = self.motor.wait(lambda r: r[0] >= t_rec, 10, since=self._index_at(t_rec))
            note = "no MotorState while the bridge is down; " + (
                f"first state after {'SIGCONT' if fault == 'sigstop' else 'restart'}: "
                f"{'zero' if first and first[2] == 0.0 and first[3] == 0.0 else 'NON-ZERO'} torque ({first[4] if first else '?'})"
            )
        if t_zero is None and not bridge:
            note = "torque never went to zero"
        res = FaultResult(service, fault, zero_ms, recover, startup_s=startup,
                          alive_to_guiding_s=None if (t_guide is None or t_alive is None) else t_guide - t_alive,
                          held_zero=held, note=note)  # fmt: skip
        self.results.append(res)
        self.log(f"{service}:{fault}: zero {zero_ms if zero_ms is None else round(zero_ms, 1)} ms, "
                 f"recover {recover if recover is None else round(recover, 2)} s {note}")  # fmt: skip
        return res

    def router_restart(self, *, down_s: float = 0.5, runway_m: float = 6.0) -> dict[str, Any]:
        """SIGKILL the router, restart it on the same port after ``down_s``; every service must reconnect by itself."""
        stack = self.h.stack
        self.prepare(runway_m)
        bridge_status_before = self._status("motor-bridge")
        t_kill = time.time()
        stack.signal("router", signal.SIGKILL)
        stack.stop("router")
        time.sleep(down_s)
        t_restart = time.time()
        stack.start_router()
        names = [n for n in stack.children if n != "router"]
        deadline = time.monotonic() + 30
        t_tokens = None
        while time.monotonic() < deadline:
            try:
                alive = set(self.h.alive(timeout=0.3))
            except Exception:  # noqa: BLE001 - the harness session is reconnecting too
                alive = set()
            if set(names) <= alive:
                t_tokens = time.time()
                break
            time.sleep(0.05)
        t_guide = self.wait_guiding(t_restart, timeout=30)
        after = self._status("motor-bridge", newer_than=t_guide or time.time())
        stale = None  # bridge ticks at zero torque (state stale) during the outage: seen by its own counters
        if bridge_status_before is not None and after is not None:
            stale = after.counters.get("state.stale", 0) - bridge_status_before.counters.get("state.stale", 0)
        out = {
            "router_restart_recover_s": None if t_guide is None else round(t_guide - t_restart, 3),
            "router_tokens_back_s": None if t_tokens is None else round(t_tokens - t_restart, 3),
            "router_down_s": round(t_restart - t_kill, 3),
            "router_outage_bridge_stale_ticks": stale,
        }
        self.log(f"router restart: {out}")
        return out

    def _status(self, service: str, newer_than: float | None = None, timeout: float = 5.0) -> Any:
        from shared.bus.messages import ServiceStatus

        c = self.h.collect(self.keys.status(service), ServiceStatus)
        try:
            return c.wait_for(lambda m: newer_than is None or m.stamp_s >= newer_than, timeout=timeout)
        except AssertionError:
            return None

    def crashed(self) -> list[str]:
        """Children that exited without being asked to."""
        return [n for n, c in self.h.stack.children.items() if not c.alive()]


def fault_summary(results: Iterable[FaultResult]) -> dict[str, Any]:
    """``{"zero_torque_ms": {"svc:fault": worst}, "recover_s": {...}, ...}`` (worst over repeated trials)."""
    zero: dict[str, Any] = {}
    rec: dict[str, Any] = {}
    startup: dict[str, Any] = {}
    a2g: dict[str, Any] = {}
    held: dict[str, Any] = {}
    notes: dict[str, str] = {}

    def worst(d: dict[str, Any], k: str, v: float | None, nd: int) -> None:
        if v is None:
            d.setdefault(k, None)
            if d[k] is None:
                d[k] = None
            return
        v = round(v, nd)
        d[k] = v if d.get(k) is None else max(d[k], v)

    for r in results:
        k = f"{r.service}:{r.fault}"
        worst(zero, k, r.zero_torque_ms, 1)
        worst(rec, k, r.recover_s, 3)
        if r.startup_s is not None:
            worst(startup, k, r.startup_s, 3)
        if r.alive_to_guiding_s is not None:
            worst(a2g, k, r.alive_to_guiding_s, 3)
        if r.held_zero is not None:
            held[k] = held.get(k, True) and r.held_zero
        if r.note:
            notes[k] = r.note
    return {"zero_torque_ms": zero, "recover_s": rec, "startup_s": startup, "alive_to_guiding_s": a2g,
            "held_zero": held, "notes": notes}  # fmt: skip



def run_fault_matrix(services: Sequence[str] = FAULT_ORDER, faults: Sequence[str] = FAULTS, *, trials: int = 3,
                     hold_s: float = 2.0, router: bool = True, log_dir: Path | None = None,
                     log: Callable[[str], None] | None = None) -> dict[str, Any]:  # fmt: skip
    """``humanav bench faults``: every fault on every one of ``services`` during one simulated mission, the
    controller's SIGKILL / SIGSTOP ``trials`` times in all (worst reported), then a router restart.

    Raises ReliabilityError for an unknown service or fault or a run that cannot be carried out, LaunchError
    when the stack does not start."""
    import tempfile

    from services.harness import Harness
    from shared.settings import get_settings

    for s in services:
        if s not in ONLINE:
            raise ReliabilityError(f"unknown service {s!r}; choose from {', '.join(ONLINE)}")
    for f in faults:
        if f not in FAULTS:
            raise ReliabilityError(f"unknown fault {f!r}; choose from {', '.join(FAULTS)}")
    router_res: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="humanav-faults-") as tmp:
        with Harness(env={"HUMANAV_LOG_LEVEL": "WARNING"}, log_dir=log_dir or Path(tmp) / "logs") as h:
            run = MissionRun(h, log=log).open()
            for svc in services:
                for fault in faults:
                    run.inject(svc, fault, hold_s=hold_s)
            if "controller" in services:
                for _ in range(max(0, trials - 1)):
                    for fault in ("sigkill", "sigstop"):
                        if fault in faults:
                            run.inject("controller", fault, hold_s=hold_s)
            if router:
                router_res = run.router_restart()
            crashed = run.crashed()
            bad = run.bad_commands_applied()
    summ = fault_summary(run.results)
    zero = summ["zero_torque_ms"]
    return {
        "zero_torque_ms": zero,
        "recover_s": summ["recover_s"],
        "bad_commands_applied": bad,
        "router_restart_recover_s": router_res.get("router_restart_recover_s"),
        "sigkill_zero_torque_ms": zero.get("controller:sigkill"),
        "sigstop_zero_torque_ms": zero.get("controller:sigstop"),
        "startup_s": summ["startup_s"],
        "alive_to_guiding_s": summ["alive_to_guiding_s"],
        "held_zero": summ["held_zero"],
        "router": router_res,
        "crashes": len(crashed),
        "motor_states_checked": run.states_seen,
        "bad_examples": run.bad_examples,
        "segments": run.segments,
        "trials": trials,
        "hold_s": hold_s,
        "watchdog_s": get_settings().motor.watchdog_s,
        "confidence_timeout_s": get_settings().controller.confidence_timeout_s,
        "notes": summ["notes"],
        "effects": {s: EXPECTED_EFFECT[s] for s in services},
        "runs": [r.to_dict() for r in run.results],
    }
