"""Scenario runner library: one simulated world (walker + person + camera + walls) per run.

:class:`SimWorld` is what the motor bridge's ``sim`` driver steps (services/motor_bridge/
sim_driver.py) and what the library tests run without any bus: ``world.step(dt, τ_l, τ_r)``
advances the other people of the scenario (:mod:`shared.sim.crowd`, ``world.peds``), the person
(who reacts to the torque they feel and makes room for the others), the walker dynamics (with wall
collisions), the encoders and the floor camera, and returns a :class:`WorldStep` with the
events of that step (``start``, ``collision`` — once per wall contact —, ``pedestrian`` — once per
contact of the walker's footprint with another person's disc —, ``goal`` when the walker
first comes within ``controller.goal_tolerance_m`` of the mission goal, ``stop`` when the person arrives
at their own goal). The walker passes through people (only walls stop it): a contact is counted, not
prevented.

:func:`run_offline` closes the loop in-process with an optional torque function (guidance
off when None) — used by the tests and for tuning; the demo (``humanav demo``) runs the
same worlds inside the real stack instead.

:data:`DEMO_SCENARIOS` are the default demo runs per map: start, goal and the wrong exit of
the ``deviating`` and ``forcing`` profiles; :data:`DEMO_EXTRA_PROFILES` the profiles the demo
runs there besides the five bundled ones.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from shared.sim.camera import CameraParams, FloorCamera, Sighting
from shared.sim.crowd import Crowd, CrowdError, PedState, build_crowd
from shared.sim.intent import intended_path
from shared.sim.people import Person, PersonAct
from shared.sim.profiles import Profile, get_profile, with_yielding
from shared.sim.walker_model import Walker, WalkerState, WalkerStep, Walls

# start [x, y, θ], goal, wrong exit (of the deviating / forcing profiles) per bundled map
DEMO_SCENARIOS: dict[str, dict[str, Any]] = {
    # cross: from the west arm, turn left into the north arm; the wrong exit goes straight on (east)
    "cross": {"start": [4.0, 10.0, 0.0], "goal": [10.0, 16.0], "wrong_goal": [15.5, 10.0]},
    # Povo 2 atrium: from inside the west door to the east bay; the wrong exit is the south corridor
    # (the route from the door itself passes a corner at 0.25 m: closer than the walker's footprint)
    "povo2Atrium": {"start": [-1.5, 1.0, 0.0], "goal": "east_bay", "wrong_goal": "south_corridor"},
}
# per map, the demo's profiles besides the bundled five: on the atrium ``reckless`` walks past the
# bay up the stairs (a danger zone) to the north passage
DEMO_EXTRA_PROFILES: dict[str, list[str]] = {"povo2Atrium": ["reckless"]}

# ``humanav demo --scenario NAME``: other people on each map's demo run (shared.settings.PedestrianSpec fields).
# crossing: one person crosses the walker's path just when the walker gets there (without anyone making room
# they would touch), in view for 3–4 s before it gets there: on the cross diagonally over the junction from
# the east arm's corner (across the walker's left turn), on the atrium from the north wall across the hall
# into the south corridor. crowd: the crossing person, a real THÖR3 person crossing further on and a real
# ETH/UCY (students003) person (on the cross: coming the other way, 0.9 m to the walker's left; on the
# atrium: crossing early). Person k > 0 of ``--people`` gets the same people at
# other times, places and speeds (see :func:`scenario_pedestrians`).
CROSSING: dict[str, dict[str, Any]] = {
    "cross": {"id": "p1", "route_s_m": 5.6, "side": "right", "t_s": 9.5, "speed_mps": 1.2},
    "povo2Atrium": {"id": "p1", "route_s_m": 7.0, "heading_rad": -math.pi / 2, "t_s": 11.5, "speed_mps": 1.2},
}
CROWD_EXTRA: dict[str, list[dict[str, Any]]] = {
    "cross": [
        {"id": "thor", "kind": "recorded", "dataset": "thor3", "route_s_m": 7.5, "side": "left", "t_s": 13.0},
        {"id": "ethucy", "kind": "recorded", "dataset": "eth_ucy/students003", "route_s_m": 3.0, "lateral_m": 0.9,
         "heading_rad": math.pi, "t_s": 5.0},
    ],
    "povo2Atrium": [
        {"id": "thor", "kind": "recorded", "dataset": "thor3", "route_s_m": 9.0, "side": "left", "t_s": 16.0},
        {"id": "ethucy", "kind": "recorded", "dataset": "eth_ucy/students003", "route_s_m": 3.5, "side": "left", "t_s": 6.0},
    ],
}
SCENARIOS = ("crossing", "crowd")


def scenario_pedestrians(name: str, map_name: str, person: int = 0, seed: int = 0) -> list[dict[str, Any]]:
    """The other people of demo scenario ``name`` on ``map_name`` for person ``person`` of a population: person 0
    meets them as listed above; person k > 0 with each one's time shifted by U(−1.5, 1.5) s, crossing point by
    U(−0.5, 0.5) m along the path and (scripted) speed U(0.9, 1.5) m/s, seeded by (seed, k)."""
    if name not in SCENARIOS:
        raise ScenarioError(f"unknown scenario {name!r}; known: {', '.join(SCENARIOS)}")
    if map_name not in CROSSING:
        raise ScenarioError(f"scenario {name!r} has no people for map {map_name!r}; maps: {', '.join(CROSSING)}")
    peds = [dict(CROSSING[map_name])] + ([dict(p) for p in CROWD_EXTRA[map_name]] if name == "crowd" else [])
    if person > 0:
        rng = np.random.default_rng([seed, person])
        for p in peds:
            p["t_s"] = p["t_s"] + float(rng.uniform(-1.5, 1.5))
            p["route_s_m"] = max(0.5, p["route_s_m"] + float(rng.uniform(-0.5, 0.5)))
            if p.get("kind", "scripted") == "scripted":
                p["speed_mps"] = float(rng.uniform(0.9, 1.5))
    return peds


class ScenarioError(ValueError):
    """A scenario cannot be set up (unknown map, place or profile; no path)."""


@dataclass
class WorldStep:
    walker: WalkerStep
    act: PersonAct
    sightings: list[Sighting]
    events: list[tuple[str, str]] = field(default_factory=list)


def resolve_point(fmap: Any, p: Any) -> tuple[float, float]:
    if isinstance(p, str):
        try:
            pl = fmap.place(p)
        except Exception as exc:  # noqa: BLE001 - MapError names the known places
            raise ScenarioError(str(exc)) from None
        return float(pl.x), float(pl.y)
    return float(p[0]), float(p[1])


class SimWorld:
    """Walker + person + camera + walls for one scenario (``settings.sim.scenario``-shaped)."""

    def __init__(self, settings: Any, scenario: Any, fmap: Any = None, profile: Profile | None = None) -> None:
        from shared.maps.loading import load_map

        self.settings = settings
        self.scenario = scenario
        try:
            self.fmap = fmap if fmap is not None else load_map(scenario.map or settings.maps.active)
        except Exception as exc:  # noqa: BLE001
            raise ScenarioError(f"scenario map: {exc}") from None
        prof = profile or get_profile(scenario.profile, settings)
        self.profile = with_yielding(prof, scenario.yielding)
        sx, sy = resolve_point(self.fmap, scenario.start[:2])
        self.goal = resolve_point(self.fmap, scenario.goal)
        theta0 = float(scenario.start[2]) if len(scenario.start) > 2 else None
        wrong = scenario.wrong_goal
        try:
            path, own_goal = intended_path(self.profile, self.fmap, (sx, sy), self.goal, wrong_goal=wrong, theta0=theta0,
                                           person=scenario.seed, track=scenario.track,
                                           body_clearance_m=(settings.walker.body_radius_m + settings.walker.body_offset_m
                                                             + self.profile.wall_margin_m),
                                           bridge=lambda a, b, th: self._plan_to(a[0], a[1], th, b, fitting=True))
        except Exception as exc:  # noqa: BLE001 - PathError / MapError with a reason
            raise ScenarioError(f"no intended path for profile {self.profile.name!r}: {exc}") from None
        self.intended = path
        th = theta0 if theta0 is not None else float(path.theta[0])
        if self.profile.intent == "track":  # a recorded walk: the walker starts where the person's own path does
            sx, sy = float(path.x[0]), float(path.y[0])
        w = settings.walker
        self.walls = Walls.from_map(self.fmap, w.body_radius_m)
        self.walker = Walker.from_settings(settings, state=WalkerState(x=sx, y=sy, theta=th), walls=self.walls,
                                           seed=settings.sim.seed + scenario.seed)  # fmt: skip
        self.person = Person(self.profile, path, own_goal, wheelbase=w.wheelbase_m, track=w.track_m,
                             alpha_limit=w.alpha_limit_rad, seed=scenario.seed, replan=self._replan, rejoin=self._plan_to,
                             true_goal=self.goal, clearance=self.walls.clearance, body_offset=w.body_offset_m)  # fmt: skip
        self.camera = FloorCamera(self.fmap.markers, CameraParams.from_settings(settings.sim), seed=settings.sim.seed + 7919)
        try:
            self.crowd: Crowd = build_crowd(scenario.pedestrians, self.fmap, path, seed=scenario.seed)
        except CrowdError as exc:
            raise ScenarioError(f"scenario pedestrians: {exc}") from None
        self.peds: list[PedState] = []
        self.person.pedestrians = lambda: self.peds
        self.person.reaction = replace(self.person.reaction, body_radius_m=w.body_radius_m)
        self.pedestrian_contacts = 0
        self._ped_contact: set[str] = set()
        self.t = 0.0
        self.t_start = 0.0
        self.started = False
        self._signal = False
        self.steps = 0
        self.collisions = 0
        self._in_contact = False
        self.goal_reached_t: float | None = None
        self._stopped = False
        self.last_act: PersonAct | None = None

    def _start_signal(self) -> bool:
        f = self.scenario.start_file
        if not f or self.t > 60.0:
            return True
        if self.steps % 5 == 0:
            self._signal = os.path.exists(f)
        return self._signal

    def _replan(self, x: float, y: float, theta: float) -> Any:
        """The persuaded person's new path to the mission goal (:meth:`_plan_to`)."""
        return self._plan_to(x, y, theta, self.goal)

    def _plan_to(self, x: float, y: float, theta: float, target: tuple[float, float], *, fitting: bool = False) -> Any:
        """A path from the walker to ``target``: on a roadmap whose clearance lets the walker's body through
        (``sim.replan_clearance_m``), else — the walker stands where that roadmap does not reach, e.g. pushed into a
        pocket narrower than the clearance at its mouth — on the default one (the way they came in); ``fitting``:
        that roadmap only (raises if it has no path: a recorded walk's gap is bridged only by a way the walker fits)."""
        from shared.planning.paths import PathError, get_prm, plan_path
        from shared.planning.prm import PRMError

        c = float(self.settings.sim.replan_clearance_m)
        if c > 0:
            try:
                return plan_path(get_prm(self.fmap, clearance=c), (x, y), target, theta0=theta)
            except (PathError, PRMError, ValueError):
                if fitting:
                    raise
        return plan_path(self.fmap, (x, y), target, theta0=theta)

    @property
    def state(self) -> WalkerState:
        return self.walker.state

    def goal_distance(self) -> float:
        s = self.walker.state
        return math.hypot(s.x - self.goal[0], s.y - self.goal[1])

    def step(self, dt: float, torque_l: float, torque_r: float) -> WorldStep:
        events: list[tuple[str, str]] = []
        if not self.started:
            if self.t + 1e-9 < self.scenario.start_delay_s or not self._start_signal():  # the person waits
                self.t += dt
                self.steps += 1
                ws = self.walker.step(dt, 0.0, torque_l, torque_r, 0.0, 0.0)
                s = self.walker.state
                return WorldStep(ws, PersonAct(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False), self.camera.step(dt, s.x, s.y, s.theta))
            self.started = True
            self.t_start = self.t
            s = self.walker.state
            events.append(("start", f"profile={self.profile.name} start=({s.x:.2f},{s.y:.2f},{s.theta:.2f}) "
                                    f"goal=({self.goal[0]:.2f},{self.goal[1]:.2f})"))  # fmt: skip
        self.peds = self.crowd.states(self.t - self.t_start) if len(self.crowd) else []
        act = self.person.act(dt, self.walker.state, torque_l, torque_r)
        self.last_act = act
        ws = self.walker.step(dt, act.v, torque_l, torque_r, act.effort_l, act.effort_r)
        if ws.collided:
            self.person.v = 0.0  # the person stops when the walker hits a wall
            if not self._in_contact:
                self.collisions += 1
                s = self.walker.state
                events.append(("collision", f"wall contact at ({s.x:.2f},{s.y:.2f}) t={self.t - self.t_start:.2f}s"))
        self._in_contact = ws.collided
        s = self.walker.state
        if self.peds:
            events.extend(self._pedestrian_contacts())
        sightings = self.camera.step(dt, s.x, s.y, s.theta)
        self.t += dt
        self.steps += 1
        if self.goal_reached_t is None and self.goal_distance() < self.settings.controller.goal_tolerance_m:
            self.goal_reached_t = self.t - self.t_start
            events.append(("goal", f"goal reached t={self.goal_reached_t:.2f}s"))
        if self.person.arrived and not self._stopped:
            self._stopped = True
            events.append(("stop", f"person arrived at own goal ({self.person.goal[0]:.2f},{self.person.goal[1]:.2f})"))
        return WorldStep(ws, act, sightings, events)


    def pedestrian_gaps(self) -> list[tuple[str, float]]:
        """(id, gap) between the walker's footprint and each person present now (≤ 0: contact)."""
        bx, by = self.walker.body_centre()
        r = self.walker.params.body_radius_m
        return [(q.id, math.hypot(q.x - bx, q.y - by) - q.radius - r) for q in self.peds]

    def _pedestrian_contacts(self) -> list[tuple[str, str]]:
        out = []
        now = set()
        for pid, gap in self.pedestrian_gaps():
            if gap <= 0.0:
                now.add(pid)
                if pid not in self._ped_contact:
                    self.pedestrian_contacts += 1
                    s = self.walker.state
                    out.append(("pedestrian", f"contact with pedestrian {pid} at ({s.x:.2f},{s.y:.2f}) "
                                              f"t={self.t - self.t_start:.2f}s v={s.v:.2f}"))  # fmt: skip
        self._ped_contact = now
        return out


# ---------------------------------------------------------------------- offline closed loop
TorqueFn = Callable[[float, SimWorld], tuple[float, float]]


@dataclass
class OfflineTrace:
    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    torque: np.ndarray  # (n, 2)
    effort: np.ndarray  # (n, 2)
    events: list[tuple[float, str, str]]
    world: SimWorld

    @property
    def goal_reached(self) -> bool:
        return self.world.goal_reached_t is not None


def run_offline(world: SimWorld, duration_s: float, *, dt: float = 0.01, torque: TorqueFn | None = None,
                stop_at_goal: bool = True) -> OfflineTrace:
    """Step ``world`` for ``duration_s`` with the torque function (None = guidance off)."""
    n = int(round(duration_s / dt))
    ts, xs, ys, ths, tq, ef, evs = [], [], [], [], [], [], []
    tl = tr = 0.0
    for _ in range(n):
        if torque is not None:
            tl, tr = torque(world.t, world)
        r = world.step(dt, tl, tr)
        s = world.state
        ts.append(world.t)
        xs.append(s.x)
        ys.append(s.y)
        ths.append(s.theta)
        tq.append((tl, tr))
        ef.append((r.act.effort_l, r.act.effort_r))
        evs.extend((world.t, k, d) for k, d in r.events)
        if world.person.arrived and world.person.v == 0.0:
            break
        if stop_at_goal and world.goal_reached_t is not None and world.t - world.t_start - world.goal_reached_t > 1.0:
            break
    return OfflineTrace(np.array(ts), np.array(xs), np.array(ys), np.array(ths), np.array(tq).reshape(-1, 2),
                        np.array(ef).reshape(-1, 2), evs, world)  # fmt: skip


def make_world(profile: str, map_name: str = "cross", *, settings: Any = None, **overrides: Any) -> SimWorld:
    """A :class:`SimWorld` for a demo scenario of a bundled map (overrides: start, goal, wrong_goal, seed, yielding)."""
    from shared.settings import SimScenario, get_settings

    settings = settings or get_settings()
    base = dict(DEMO_SCENARIOS.get(map_name, {}))
    base.update(overrides)
    base.setdefault("map", map_name)
    sc = SimScenario(profile=profile, **base)
    return SimWorld(settings, sc)
