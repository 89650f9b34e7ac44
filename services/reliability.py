"""Reliability suite (issue 10): faults, malformed input, load and soak, data safety.

Library behind ``humanav bench faults | fuzz | soak | load | datasafety`` and tests/faults/.
Everything runs real processes on a loopback router (:class:`services.harness.Harness`).

- :class:`MissionRun` runs a simulated mission (cross map, ``diligent`` person, west arm →
  east arm by default) through the five online services and records every MotorState
  (``bad`` counts any applied torque that is non-finite or beyond ``motor.torque_limit_nm``;
  a NaN MotorState cannot even be decoded, so the harness's own ``rejected.motor/state``
  counter is added). :meth:`MissionRun.inject` applies one fault (``sigkill``, ``sigstop``
  for ``hold_s`` then SIGCONT, ``restart`` = SIGTERM + start) to one service and measures the
  time from the fault to zero applied torque and from the restart / SIGCONT to guiding
  again; :meth:`MissionRun.router_restart` kills the router and restarts it on the same port.
- :func:`fuzz_targets` / :class:`Fuzzer`: malformed payloads (shared.bus.fuzzing) on every key a
  running service subscribes to (``services.registry.ServiceSpec.subscribes``), published
  reliably with BLOCK congestion control and paced, plus the expected rejection count per
  (service, counter) = payloads on the key × its subscribers.
- :class:`RssSampler` and :func:`rss_growth`: resident memory of every process over a soak.
- :func:`api_load`: concurrent status / destination clients (httpx async).
- :func:`api_kill_trials` / :func:`build_kill_trials`: kill -9 of the API and of a
  behavioural-map build at random moments; the store must stay consistent and every earlier
  map and artefact intact.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import signal
import statistics
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from shared.bus.keys import Keys

FIVE = ("motor-bridge", "localiser", "reconstructor", "classifier", "controller")
PER_RUN = ("motor-bridge", "localiser", "reconstructor", "controller")  # restarted for each mission segment
FAULTS = ("sigstop", "sigkill", "restart")
FAULT_ORDER = ("controller", "localiser", "reconstructor", "classifier", "motor-bridge")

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


class ReliabilityError(RuntimeError):
    """A reliability run could not be carried out (stack did not start, mission never guided…)."""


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


def straight_mission(x0: float, y0: float, x1: float, y1: float, mission_id: str, robot_id: str = "walker1") -> Any:
    from services.cli.online_cli import straight_mission as sm

    return sm(x0, y0, x1, y1, mission_id).model_copy(update={"robot_id": robot_id})


def mission_for(start: Sequence[float], goal: Sequence[float], map_name: str, mission_id: str, robot_id: str = "walker1") -> Any:
    """The behavioural-map route when available (as ``humanav bench loop``), else a straight route."""
    import contextlib as _cl
    import io

    from services.cli.online_cli import _mission_for

    with _cl.redirect_stderr(io.StringIO()):
        m = _mission_for((float(start[0]), float(start[1]), float(start[2]) if len(start) > 2 else 0.0),
                         (float(goal[0]), float(goal[1])), map_name)  # fmt: skip
    return m.model_copy(update={"mission_id": mission_id, "robot_id": robot_id})


class MissionRun:
    """A simulated mission through the five online services, with fault injection.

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
        self.mission = mission_for(self.start, self.goal, self.map_name, f"rel-{self.segments}", self.keys.robot_id)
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


# ====================================================================== fuzzing
FAMILY_WEIGHTS: dict[str, float] = {"bytes": 0.25, "shape": 0.25, "value": 0.25, "robot": 0.24, "huge": 0.01}


@dataclass(frozen=True)
class FuzzTarget:
    """One key to fuzz, its model and who must reject what arrives on it."""

    attr: str
    key: str
    model_name: str
    subscribers: tuple[tuple[str, str], ...]  # (service, counter in its status, e.g. "rejected.pose")
    query: bool = False

    @property
    def model(self) -> Any:
        from shared.bus import messages

        return getattr(messages, self.model_name)


def resolve_key(keys: Keys, attr: str) -> str:
    """``"pose"`` → keys.pose; ``"heartbeat:controller"`` → keys.heartbeat("controller"); ``"status:*"`` → keys.status("fuzz")."""
    name, _, arg = attr.partition(":")
    if arg:
        return getattr(keys, name)("fuzz" if arg == "*" else arg)  # type: ignore[no-any-return]
    return getattr(keys, name)  # type: ignore[no-any-return]


def rejected_counter(service: str, key: str) -> str:
    """The status counter a service increments for a bad payload on ``key``.

    Every process counts ``rejected.<topic>`` (shared.bus.session: ``motor/state`` →
    ``rejected.motor/state``); the API watches every service's status on one wildcard
    subscriber and counts those as ``rejected.status``."""
    from shared.bus.session import topic_of

    topic = topic_of(key)
    if service == "api" and topic.startswith("status/"):
        topic = "status"
    return f"rejected.{topic}"


def fuzz_targets(keys: Keys, services: Iterable[str]) -> list[FuzzTarget]:
    from services import registry

    by_key: dict[tuple[str, str, str], list[tuple[str, str]]] = {}
    for name in services:
        for attr, model_name in registry.get(name).subscribes:
            key = resolve_key(keys, attr)
            by_key.setdefault((attr, key, model_name), []).append((name, rejected_counter(name, key)))
    return [FuzzTarget(a, k, m, tuple(subs), query=(a == "classify")) for (a, k, m), subs in by_key.items()]


def weighted_payloads(model: Any, valid: Any, count: int, seed: int = 0,
                      weights: Mapping[str, float] = FAMILY_WEIGHTS) -> Iterator[tuple[str, bytes]]:  # fmt: skip
    """``count`` payloads of ``shared.bus.fuzzing``'s families drawn with ``weights``, each one rejected."""
    import numpy as np

    from shared.bus.fuzzing import FAMILIES, is_rejected, malformed

    fams = [f for f in FAMILIES if weights.get(f, 0) > 0]
    p = np.array([weights[f] for f in fams], float)
    p /= p.sum()
    rng = np.random.default_rng(seed)
    produced = 0
    while produced < count:
        fam = fams[int(rng.choice(len(fams), p=p))]
        b = malformed(model, valid, rng, fam)
        if is_rejected(b, model, valid.robot_id):
            produced += 1
            yield fam, b


@dataclass
class FuzzPlan:
    targets: list[FuzzTarget]
    payloads: dict[str, list[tuple[str, bytes]]]  # key → [(family, bytes)]

    @property
    def total(self) -> int:
        return sum(len(v) for v in self.payloads.values())

    def expected(self) -> dict[tuple[str, str], int]:
        """(service, counter) → rejections expected."""
        out: dict[tuple[str, str], int] = {}
        for t in self.targets:
            n = len(self.payloads[t.key])
            for svc, counter in t.subscribers:
                out[(svc, counter)] = out.get((svc, counter), 0) + n
        return out

    def families(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for v in self.payloads.values():
            for fam, _ in v:
                out[fam] = out.get(fam, 0) + 1
        return out

    def bytes_total(self) -> int:
        return sum(len(b) for v in self.payloads.values() for _, b in v)


def make_plan(keys: Keys, services: Iterable[str], total: int, seed: int = 0,
              weights: Mapping[str, float] = FAMILY_WEIGHTS) -> FuzzPlan:  # fmt: skip
    """Split ``total`` payloads evenly over every subscribed key of ``services``."""
    from shared.bus.fuzzing import example

    targets = fuzz_targets(keys, services)
    if not targets:
        raise ReliabilityError("no subscribed keys to fuzz (services.registry subscribes is empty)")
    per = -(-total // len(targets))
    payloads: dict[str, list[tuple[str, bytes]]] = {}
    for i, t in enumerate(targets):
        valid = example(t.model, keys.robot_id)
        payloads[t.key] = list(weighted_payloads(t.model, valid, per, seed=seed * 1000 + i, weights=weights))
    return FuzzPlan(targets, payloads)


class Fuzzer:
    """Publishes a :class:`FuzzPlan` on an open session: reliable, BLOCK congestion control, paced.

    Publications interleave the keys; ``rate_hz`` bounds payloads per second and
    ``bytes_per_s`` the volume (the few multi-MB payloads wait their turn). Queryable keys
    (``classify``) are fuzzed with ``get`` from a second thread; each bad query must be
    answered with an error reply.
    """

    def __init__(self, session: Any, plan: FuzzPlan, *, rate_hz: float = 700.0, bytes_per_s: float = 30e6,
                 stop: threading.Event | None = None) -> None:  # fmt: skip
        self.session = session
        self.stop = stop or threading.Event()
        self.plan = plan
        self.rate_hz = rate_hz
        self.bytes_per_s = bytes_per_s
        self.sent: dict[str, int] = {k: 0 for k in plan.payloads}
        self.query_errors = 0
        self.query_no_reply = 0
        self.t_start = self.t_end = 0.0

    def run(self) -> None:
        import zenoh

        pubs = {}
        pub_keys = [t.key for t in self.plan.targets if not t.query]
        q_keys = [t.key for t in self.plan.targets if t.query]
        for k in pub_keys:
            pubs[k] = self.session.declare_publisher(
                k, congestion_control=zenoh.CongestionControl.BLOCK, reliability=zenoh.Reliability.RELIABLE, express=False
            )
        time.sleep(0.5)  # let the router propagate the publishers' routes
        share = len(q_keys) / max(1, len(q_keys) + len(pub_keys))
        self.t_start = time.time()
        qt = threading.Thread(target=self._queries, args=(q_keys, self.rate_hz * share), daemon=True)
        qt.start()
        order = [(k, i) for i in range(max((len(self.plan.payloads[k]) for k in pub_keys), default=0)) for k in pub_keys
                 if i < len(self.plan.payloads[k])]  # fmt: skip
        rate = self.rate_hz * (1 - share) if q_keys else self.rate_hz
        t0 = time.monotonic()
        volume = 0.0
        for n, (k, i) in enumerate(order):
            if self.stop.is_set():
                break
            b = self.plan.payloads[k][i][1]
            pubs[k].put(b)
            self.sent[k] += 1
            volume += len(b)
            due = max(n / rate, volume / self.bytes_per_s)
            wait = t0 + due - time.monotonic()
            if wait > 0:
                time.sleep(wait)
        qt.join()
        self.t_end = time.time()
        for p in pubs.values():
            with contextlib.suppress(Exception):
                p.undeclare()

    def _queries(self, keys: list[str], rate: float) -> None:
        from shared.bus.messages import ClassifyReply, DecodeError, decode

        t0 = time.monotonic()
        n = 0
        for k in keys:
            for _fam, b in self.plan.payloads[k]:
                if self.stop.is_set():
                    return
                got = False
                for reply in self.session.get(k, payload=b, timeout=20.0):
                    if reply.ok is None:
                        continue
                    got = True
                    with contextlib.suppress(DecodeError):
                        if decode(reply.ok.payload.to_bytes(), ClassifyReply).error:
                            self.query_errors += 1
                if not got:
                    self.query_no_reply += 1
                self.sent[k] += 1
                n += 1
                wait = t0 + n / max(rate, 1.0) - time.monotonic()
                if wait > 0:
                    time.sleep(wait)


class StatusBoard:
    """The latest ServiceStatus of every service (``status/*``)."""

    def __init__(self, bus: Any) -> None:
        from shared.bus.messages import ServiceStatus

        self.latest: dict[str, Any] = {}
        self._lock = threading.Lock()
        bus.subscribe(bus.keys.status_all, ServiceStatus, self._on)

    def _on(self, m: Any) -> None:
        with self._lock:
            self.latest[m.service] = m

    def counters(self, service: str) -> dict[str, int]:
        with self._lock:
            m = self.latest.get(service)
            return dict(m.counters) if m is not None else {}

    def wait_fresh(self, services: Iterable[str], after: float, timeout: float = 10.0) -> bool:
        deadline = time.monotonic() + timeout
        wanted = list(services)
        while time.monotonic() < deadline:
            with self._lock:
                if all(s in self.latest and self.latest[s].stamp_s >= after for s in wanted):
                    return True
            time.sleep(0.05)
        return False


def count_rejections(board: StatusBoard, baseline: Mapping[str, Mapping[str, int]],
                     expected: Mapping[tuple[str, str], int], timeout: float = 30.0) -> dict[tuple[str, str], int]:  # fmt: skip
    """Counter deltas since ``baseline``; waits until each reaches its expectation or stops moving."""
    deadline = time.monotonic() + timeout
    last: dict[tuple[str, str], int] = {}
    stable_since = time.monotonic()
    while True:
        now = {(s, c): board.counters(s).get(c, 0) - baseline.get(s, {}).get(c, 0) for (s, c) in expected}
        if all(now[k] >= expected[k] for k in expected):
            time.sleep(1.2)  # one more status period: nothing beyond the expectation
            return {(s, c): board.counters(s).get(c, 0) - baseline.get(s, {}).get(c, 0) for (s, c) in expected}
        if now != last:
            last, stable_since = now, time.monotonic()
        if time.monotonic() - stable_since > 5.0 or time.monotonic() > deadline:
            return now
        time.sleep(0.2)


# ====================================================================== memory
class RssSampler:
    """Samples the resident set size of named processes every ``period_s`` (psutil), in a thread."""

    def __init__(self, pids: Mapping[str, int] | Callable[[], Mapping[str, int]], period_s: float = 1.0) -> None:
        self._pids = pids
        self.period_s = period_s
        self.samples: dict[str, list[tuple[float, int]]] = {}
        self.t0 = time.monotonic()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="rss", daemon=True)

    def start(self) -> RssSampler:
        self.t0 = time.monotonic()
        self._thread.start()
        return self

    def sample_once(self) -> None:
        import psutil

        pids = self._pids() if callable(self._pids) else self._pids
        t = time.monotonic() - self.t0
        for name, pid in pids.items():
            with contextlib.suppress(psutil.Error):
                self.samples.setdefault(name, []).append((t, int(psutil.Process(pid).memory_info().rss)))

    def _run(self) -> None:
        while not self._stop.is_set():
            self.sample_once()
            self._stop.wait(self.period_s)

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(5)


def rss_growth(samples: Sequence[tuple[float, int]], *, base: tuple[float, float] = (60.0, 120.0),
               last_s: float = 60.0) -> dict[str, float | None]:  # fmt: skip
    """Median RSS of the ``base`` window (minute 2, after warm-up) against the median of the last ``last_s``."""
    if not samples:
        return {"base_mb": None, "last_mb": None, "growth_pct": None}
    t_end = samples[-1][0]
    b = [r for t, r in samples if base[0] <= t < base[1]]
    last = [r for t, r in samples if t >= t_end - last_s]
    if not b or not last:
        return {"base_mb": None, "last_mb": None, "growth_pct": None}
    mb, ml = statistics.median(b), statistics.median(last)
    return {"base_mb": round(mb / 2**20, 2), "last_mb": round(ml / 2**20, 2), "growth_pct": round(100.0 * (ml - mb) / mb, 2)}


# ====================================================================== API load
def api_load(base_url: str, token: str, *, robot_id: str = "walker1", clients: int = 50, seconds: float = 30.0,
             destination_every: int = 10, places: Sequence[str] = ("east", "north"), map_id: str = "cross") -> dict[str, Any]:  # fmt: skip
    """``clients`` concurrent clients for ``seconds``: GET status, and every ``destination_every``-th request of a
    client a POST destination (0 = none). Errors = transport errors and any status ≥ 400."""
    import asyncio

    import httpx
    import numpy as np

    lat: dict[str, list[float]] = {"status": [], "destination": []}
    errors: list[str] = []
    counts = {"status": 0, "destination": 0}

    async def client(i: int, c: httpx.AsyncClient, stop_at: float) -> None:
        n = 0
        while time.monotonic() < stop_at:
            n += 1
            kind = "destination" if destination_every and (n + i) % destination_every == 0 else "status"
            t0 = time.perf_counter()
            try:
                if kind == "status":
                    r = await c.get(f"/robots/{robot_id}/status")
                else:
                    place = places[(n + i) % len(places)]
                    r = await c.post(f"/robots/{robot_id}/destination", json={"place": place, "map_id": map_id},
                                     headers={"Authorization": f"Bearer {token}"})  # fmt: skip
                ok = r.status_code < 400
                if not ok:
                    errors.append(f"{kind} {r.status_code}: {r.text[:160]}")
            except httpx.HTTPError as exc:
                errors.append(f"{kind} {type(exc).__name__}: {exc}"[:200])
                ok = False
            counts[kind] += 1
            if ok:
                lat[kind].append((time.perf_counter() - t0) * 1000.0)

    async def main() -> float:
        limits = httpx.Limits(max_connections=clients, max_keepalive_connections=clients)
        async with httpx.AsyncClient(base_url=base_url, timeout=30.0, limits=limits) as c:
            t0 = time.monotonic()
            await asyncio.gather(*(client(i, c, t0 + seconds) for i in range(clients)))
            return time.monotonic() - t0

    wall = asyncio.run(main())

    def pct(v: list[float], q: float) -> float | None:
        return round(float(np.percentile(v, q)), 2) if v else None

    total = counts["status"] + counts["destination"]
    return {
        "clients": clients, "seconds": round(wall, 2), "requests": total, "errors": len(errors),
        "error_examples": sorted(set(errors))[:5], "rps": round(total / wall, 1),
        "status": {"requests": counts["status"], "p50_ms": pct(lat["status"], 50), "p99_ms": pct(lat["status"], 99),
                   "max_ms": round(max(lat["status"]), 2) if lat["status"] else None},
        "destination": {"requests": counts["destination"], "p50_ms": pct(lat["destination"], 50),
                        "p99_ms": pct(lat["destination"], 99),
                        "max_ms": round(max(lat["destination"]), 2) if lat["destination"] else None},
    }  # fmt: skip


# ====================================================================== data safety
def _sha(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


@dataclass
class StoreSnapshot:
    maps: dict[str, tuple[str, str, str]]  # id → (content_hash, file, sha256 of the file)
    artefacts: dict[str, tuple[str, str, str]]  # id → (map_id, path, sha256 of the file)
    active: dict[str, str | None]

    @classmethod
    def take(cls, data_dir: Path) -> StoreSnapshot:
        """Read the registry without recovery (safe while the API runs: SQLite WAL readers)."""
        from services.api.store import Store

        s = Store(data_dir, recover=False)
        try:
            maps = {m.id: (m.content_hash, m.file, _sha(s.root / m.file)) for m in s.list_maps()}
            arts = {}
            for mid in maps:
                for a in s.list_artefacts(mid):
                    arts[a.id] = (a.map_id, a.path, _sha(s.root / a.path))
            active = {m.id: m.active_bmap_id for m in s.list_maps()}
        finally:
            s.close()
        return cls(maps, arts, active)


def verify_store(data_dir: Path, before: StoreSnapshot, *, mutable_maps: Iterable[str] = (),
                 recover: bool = True) -> list[str]:  # fmt: skip
    """Problems after a kill: Store.check() invariants, plus every earlier map (not in ``mutable_maps``) and
    every earlier artefact still registered with byte-identical files."""
    from services.api.store import Store

    s = Store(data_dir, recover=recover)
    try:
        problems = list(s.check())
        maps = {m.id: m for m in s.list_maps()}
        mutable = set(mutable_maps)
        for mid, (h, file, sha) in before.maps.items():
            if mid in mutable:
                continue
            m = maps.get(mid)
            if m is None:
                problems.append(f"earlier map {mid} lost")
            elif m.content_hash != h or m.file != file or _sha(s.root / m.file) != sha:
                problems.append(f"earlier map {mid} changed")
        for aid, (mid, path, sha) in before.artefacts.items():
            if mid in mutable and mid not in maps:
                continue
            try:
                a = s.get_artefact(aid)
            except Exception:  # noqa: BLE001
                problems.append(f"earlier artefact {aid} lost")
                continue
            p = s.root / a.path
            if a.path != path or not p.is_file() or _sha(p) != sha:
                problems.append(f"earlier artefact {aid} changed or missing")
        for mid, m in maps.items():
            if m.active_bmap_id is not None:
                with contextlib.suppress(Exception):
                    s.get_artefact(m.active_bmap_id, mid)
                    continue
                problems.append(f"map {mid}: active behavioural map {m.active_bmap_id} not registered for it")
        for j in s.list_jobs():
            if recover and j.state in ("queued", "running"):
                problems.append(f"job {j.id} still {j.state} after recovery")
    finally:
        s.close()
    return problems


def geojson_variant(i: int, vertices: int = 2000) -> bytes:
    """A valid GeoJSON map (the cross map, boundary subdivided to ``vertices`` points, a name of its own)."""
    from shared import maps as map_io
    from shared.maps.loading import load_map

    gj = map_io.to_geojson(load_map("cross"))
    wall = next(f for f in gj["features"] if f["properties"].get("kind") == "wall")
    ring = wall["geometry"]["coordinates"][0]
    per = max(1, vertices // max(1, len(ring) - 1))
    fine = []
    for (x0, y0), (x1, y1) in zip(ring, ring[1:], strict=False):
        for k in range(per):
            t = k / per
            fine.append([x0 + t * (x1 - x0), y0 + t * (y1 - y0)])
    fine.append(ring[0])
    wall["geometry"]["coordinates"][0] = fine
    gj["name"] = f"safety{i}"
    return json.dumps(gj).encode()


def _multipart(data: bytes, map_id: str | None = None, filename: str = "map.geojson") -> tuple[bytes, str]:
    """A multipart body for POST/PUT /maps: the file, and the ``map_id`` form field when given."""
    parts = [f'--B\r\nContent-Disposition: form-data; name="file"; filename="{filename}"\r\n\r\n'.encode() + data]
    if map_id is not None:
        parts.append(f'--B\r\nContent-Disposition: form-data; name="map_id"\r\n\r\n{map_id}'.encode())
    return b"\r\n".join(parts) + b"\r\n--B--\r\n", "multipart/form-data; boundary=B"


def _safety_api_env(tmp: Path, extra: dict[str, str] | None = None) -> tuple[Path, int, str, dict[str, str], dict[str, str]]:
    """Data dir, port, base URL, auth header and environment of an API process for the kill -9 trials
    (small behavioural-map builds so a build job is killable mid-way)."""
    from services.launcher import free_port

    data_dir = tmp / "data"
    port = free_port()
    token = "safety-token"
    env = {"HUMANAV_API__PORT": str(port), "HUMANAV_API__TOKEN": token, "HUMANAV_API__DATA_DIR": str(data_dir),
           "HUMANAV_LOG_LEVEL": "WARNING", "HUMANAV_BMAP__MAX_PATHS": "150", "HUMANAV_BMAP__MAX_ROUNDS": "1",
           **(extra or {})}  # fmt: skip
    return data_dir, port, f"http://127.0.0.1:{port}", {"Authorization": f"Bearer {token}"}, env


def api_kill_trials(trials: int, *, seed: int = 0, max_delay_s: float = 1.5, tmp: Path,
                    log: Callable[[str], None] | None = None) -> dict[str, Any]:  # fmt: skip
    """kill -9 of the real api process at random moments during mutating requests (upload, replace, patch,
    delete, destination, build start); after each kill the store (opened with recovery, as the next API start
    would) must be consistent with every earlier map and artefact intact, and the restarted API must serve."""
    import random

    import httpx

    from services.harness import Harness
    from shared.bus.messages import Pose

    log = log or (lambda s: None)
    rng = random.Random(seed)
    data_dir, port, base, auth, env = _safety_api_env(tmp, {"HUMANAV_API__POSE_MAX_AGE_S": "0"})
    ops = ("upload", "replace", "patch", "delete", "destination", "build")
    out: dict[str, Any] = {"trials": 0, "inconsistent": 0, "problems": [], "ops": {}, "api_restart_failures": 0,
                           "kill_delays_s": []}  # fmt: skip
    with Harness(env=env, log_dir=tmp / "logs") as h:
        stop = threading.Event()

        def poses() -> None:
            seq = 0
            while not stop.is_set():
                with contextlib.suppress(Exception):
                    h.publish(h.keys.pose, Pose(seq=seq, x_m=2.0, y_m=10.0, theta_rad=0.0))
                seq += 1
                stop.wait(0.1)

        pt = threading.Thread(target=poses, daemon=True)
        pt.start()
        try:
            h.start("api", timeout=120)
            # the keeper map: never touched by the trials, must survive every kill
            body, ctype = _multipart(geojson_variant(0), "keeper")
            httpx.post(f"{base}/maps", content=body, headers={**auth, "Content-Type": ctype}, timeout=60).raise_for_status()
            victims: list[str] = []
            for i in range(trials):
                op = rng.choice(ops)
                if op in ("replace", "patch", "delete") and not victims:
                    op = "upload"
                target = None
                t = None
                result: list[Any] = []
                before = StoreSnapshot.take(data_dir)
                if op == "upload":
                    target = f"victim{i}"
                    body, ctype = _multipart(geojson_variant(i + 1), target)
                    fn = lambda b=body, c=ctype: httpx.post(f"{base}/maps", content=b,  # noqa: E731
                                                            headers={**auth, "Content-Type": c}, timeout=60)
                elif op == "replace":
                    target = rng.choice(victims)
                    body, ctype = _multipart(geojson_variant(100 + i))
                    fn = lambda b=body, c=ctype, m=target: httpx.put(f"{base}/maps/{m}", content=b,  # noqa: E731
                                                                     headers={**auth, "Content-Type": c}, timeout=60)
                elif op == "patch":
                    target = rng.choice(victims)
                    fn = lambda m=target, k=i: httpx.patch(  # noqa: E731
                        f"{base}/maps/{m}", json={"places": [{"name": f"p{k}", "x": 10.0, "y": 10.0}]}, headers=auth, timeout=60)
                elif op == "delete":
                    target = rng.choice(victims)
                    fn = lambda m=target: httpx.delete(f"{base}/maps/{m}", headers=auth, timeout=60)  # noqa: E731
                elif op == "destination":
                    fn = lambda: httpx.post(f"{base}/robots/walker1/destination", json={"place": "east", "map_id": "cross"},  # noqa: E731
                                            headers=auth, timeout=60)
                else:
                    target = rng.choice(victims) if victims and rng.random() < 0.5 else "keeper2"
                    if target == "keeper2" and "keeper2" not in before.maps:
                        b2, c2 = _multipart(geojson_variant(999), "keeper2")
                        httpx.post(f"{base}/maps", content=b2, headers={**auth, "Content-Type": c2}, timeout=60)
                        before = StoreSnapshot.take(data_dir)
                    fn = lambda m=target: httpx.post(f"{base}/maps/{m}/behavioural-maps", json={"seed": 1}, headers=auth,  # noqa: E731
                                                     timeout=60)

                def call(f: Callable[[], Any] = fn) -> None:
                    try:
                        result.append(f().status_code)
                    except httpx.HTTPError as exc:
                        result.append(type(exc).__name__)

                t = threading.Thread(target=call, daemon=True)
                t.start()
                delay = rng.uniform(0.0, max_delay_s if op != "build" else 6.0)
                time.sleep(delay)
                h.stack.signal("api", signal.SIGKILL)
                t.join(30)
                h.stack.stop("api")
                time.sleep(0.2)  # a build worker notices its parent's death within 0.5 s
                _wait_jobs_dead(data_dir)
                mutable = {target} if target else set()
                problems = verify_store(data_dir, before, mutable_maps=mutable)
                out["trials"] += 1
                out["ops"][op] = out["ops"].get(op, 0) + 1
                out["kill_delays_s"].append(round(delay, 3))
                if problems:
                    out["inconsistent"] += 1
                    out["problems"].extend(f"trial {i} ({op} {target}): {p}" for p in problems[:3])
                log(f"api kill {i}: {op} {target or ''} after {delay:.2f} s → {result[0] if result else 'killed'}; "
                    f"{'OK' if not problems else problems[:2]}")  # fmt: skip
                try:
                    h.start("api", timeout=120)
                    maps = {m["id"] for m in httpx.get(f"{base}/maps", timeout=30).json()}
                    if not set(before.maps) - mutable <= maps:
                        out["problems"].append(f"trial {i}: restarted API does not list {sorted(set(before.maps) - mutable - maps)}")
                        out["inconsistent"] += 1
                    victims = sorted(m for m in maps if m.startswith("victim"))
                except Exception as exc:  # noqa: BLE001
                    out["api_restart_failures"] += 1
                    out["problems"].append(f"trial {i}: API restart failed: {exc}"[:300])
                    h.stack.stop("api")
                    h.start("api", timeout=120)
        finally:
            stop.set()
            pt.join(2)
    return out


def _wait_jobs_dead(data_dir: Path, timeout: float = 5.0) -> None:
    """Build workers exit by themselves when the API dies; wait for that (kill them after ``timeout``)."""
    import psutil

    from services.api.store import Store

    s = Store(data_dir, recover=False)
    try:
        pids = [j.pid for j in s.list_jobs() if j.pid and j.state in ("queued", "running")]
    finally:
        s.close()
    deadline = time.monotonic() + timeout
    for pid in pids:
        with contextlib.suppress(psutil.Error):
            p = psutil.Process(pid)
            if "services.api.jobs" not in " ".join(p.cmdline()):
                continue
            with contextlib.suppress(psutil.TimeoutExpired):
                p.wait(max(0.0, deadline - time.monotonic()))
                continue
            p.kill()
            p.wait(5)


def build_kill_trials(trials: int, *, seed: int = 0, tmp: Path, log: Callable[[str], None] | None = None,
                      max_delay_s: float | None = None) -> dict[str, Any]:  # fmt: skip
    """kill -9 of a behavioural-map build process at random moments, the API running: the job ends failed (or
    done, when the kill came after the commit), the API keeps serving, the store stays consistent and every
    earlier artefact is intact; a first uninterrupted build gives the earlier artefact and the build time."""
    import random

    import httpx
    import psutil

    from services.api.store import Store
    from services.harness import Harness

    log = log or (lambda s: None)
    rng = random.Random(seed)
    data_dir, port, base, auth, env = _safety_api_env(tmp)
    out: dict[str, Any] = {"trials": 0, "inconsistent": 0, "problems": [], "killed_running": 0, "completed_before_kill": 0,
                           "api_died": 0, "kill_delays_s": []}  # fmt: skip
    mid = "cross"

    def job(jid: str) -> dict[str, Any]:
        return httpx.get(f"{base}/maps/{mid}/behavioural-maps/jobs/{jid}", timeout=30).json()  # type: ignore[no-any-return]

    def wait_final(jid: str, timeout: float) -> dict[str, Any]:
        deadline = time.monotonic() + timeout
        while True:
            j = job(jid)
            if j["state"] in ("done", "failed", "cancelled") or time.monotonic() > deadline:
                return j
            time.sleep(0.1)

    with Harness(env=env, log_dir=tmp / "logs") as h:
        h.start("api", timeout=120)
        t0 = time.monotonic()
        r = httpx.post(f"{base}/maps/{mid}/behavioural-maps", json={"seed": 0, "workers": 1}, headers=auth, timeout=60)
        r.raise_for_status()
        first = wait_final(r.json()["id"], 600)
        build_s = time.monotonic() - t0
        if first["state"] != "done":
            raise ReliabilityError(f"the reference build did not finish: {first}")
        out["build_s"] = round(build_s, 2)
        hi = max_delay_s if max_delay_s is not None else build_s * 1.1
        log(f"reference build {first['artefact_id']} in {build_s:.1f} s; kills in [0, {hi:.1f}] s")
        for i in range(trials):
            before = StoreSnapshot.take(data_dir)
            r = httpx.post(f"{base}/maps/{mid}/behavioural-maps", json={"seed": i + 1, "workers": 1}, headers=auth, timeout=60)
            if r.status_code != 202:
                out["problems"].append(f"trial {i}: build start {r.status_code} {r.text[:200]}")
                continue
            jid = r.json()["id"]
            delay = rng.uniform(0.0, hi)
            pid = None
            t_start = time.monotonic()
            while pid is None and time.monotonic() - t_start < 10:
                s = Store(data_dir, recover=False)
                try:
                    pid = s.get_job(jid).pid
                finally:
                    s.close()
                if pid is None:
                    time.sleep(0.02)
            time.sleep(max(0.0, t_start + delay - time.monotonic()))
            killed = False
            with contextlib.suppress(psutil.Error, TypeError):
                p = psutil.Process(pid)  # type: ignore[arg-type]
                kids = p.children(recursive=True)
                p.send_signal(signal.SIGKILL)
                killed = True
                for k in kids:  # the build's own process pool, if any
                    with contextlib.suppress(psutil.Error):
                        k.kill()
            j = wait_final(jid, 60)
            out["trials"] += 1
            out["kill_delays_s"].append(round(delay, 3))
            if j["state"] == "done":
                out["completed_before_kill"] += 1
            elif killed:
                out["killed_running"] += 1
            if not h.stack.children["api"].alive():
                out["api_died"] += 1
            problems = verify_store(data_dir, before, recover=False)
            if j["state"] not in ("done", "failed"):
                problems.append(f"job {jid} ended {j['state']}")
            if j["state"] == "done":
                with contextlib.suppress(Exception):
                    from shared.bmap.artefact import BehaviouralMap

                    s = Store(data_dir, recover=False)
                    try:
                        a = s.get_artefact(j["artefact_id"])
                        BehaviouralMap.load(s.root / a.path)
                    except Exception as exc:  # noqa: BLE001
                        problems.append(f"finished artefact {j['artefact_id']} does not load: {exc}")
                    finally:
                        s.close()
            if problems:
                out["inconsistent"] += 1
                out["problems"].extend(f"trial {i}: {p}" for p in problems[:3])
            log(f"build kill {i}: after {delay:.2f} s → job {j['state']}; {'OK' if not problems else problems[:2]}")
        # the API still builds after all that
        r = httpx.post(f"{base}/maps/{mid}/behavioural-maps", json={"seed": 999, "workers": 1}, headers=auth, timeout=60)
        last = wait_final(r.json()["id"], 600) if r.status_code == 202 else {"state": f"HTTP {r.status_code}"}
        out["build_after_trials"] = last["state"]
        h.stack.stop("api")
        problems = verify_store(data_dir, StoreSnapshot.take(data_dir), recover=True)
        if problems:
            out["inconsistent"] += 1
            out["problems"].extend(f"final recovery: {p}" for p in problems[:3])
    return out


def summarise_datasafety(api: Mapping[str, Any] | None, build: Mapping[str, Any] | None) -> dict[str, Any]:
    res: dict[str, Any] = {}
    if api is not None:
        res["api_kill"] = {k: v for k, v in api.items() if k != "kill_delays_s"}
    if build is not None:
        res["build_kill"] = {k: v for k, v in build.items() if k != "kill_delays_s"}
    res["consistent"] = all((d or {}).get("inconsistent", 0) == 0 for d in (api, build))
    return res


def pids_of(stack: Any) -> dict[str, int]:
    return {n: c.pid for n, c in stack.children.items() if c.alive()}


def env_flag(name: str, default: str = "") -> str:
    return os.environ.get(name, default)


__all__ = [
    "FAULTS", "FAULT_ORDER", "FIVE", "PER_RUN", "EXPECTED_EFFECT", "FaultResult", "MissionRun", "fault_summary",
    "FuzzTarget", "FuzzPlan", "Fuzzer", "StatusBoard", "count_rejections", "fuzz_targets", "make_plan",
    "weighted_payloads", "resolve_key", "rejected_counter", "RssSampler", "rss_growth", "api_load",
    "StoreSnapshot", "verify_store", "api_kill_trials", "build_kill_trials", "summarise_datasafety",
    "ReliabilityError", "field",
]  # fmt: skip
