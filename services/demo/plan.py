"""The demo's runs: every person profile × controller law per map (× ``people`` seeds), as :class:`RunSpec`."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

DEFAULT_PROFILES = ("diligent", "alternative", "rough", "deviating", "forcing")
DEFAULT_CONTROLLERS = ("behavioural", "baseline")
CONTROLLERS = ("behavioural", "baseline", "fixed-lambda", "unguided")  # shared.guidance.guidance.LAWS
#: ``--scenario crossing|crowd``: the people who follow the route, the paper's law
SCENARIO_PROFILES = ("diligent", "rough")
SCENARIO_CONTROLLERS = ("behavioural",)
MAX_PEOPLE = 50
MAX_TRACK_POINTS = 2000


class DemoError(ValueError):
    """A demo that cannot be run as asked (unknown profile, controller or map; no scenario): the user can fix it."""


@dataclass
class RunSpec:
    map: str
    profile: str
    controller: str
    scenario: dict[str, Any]
    index: int = 0
    person: int = 0  # k of ``people``: scenario seed = seed + k

    @property
    def label(self) -> str:
        base = f"{self.map}/{self.profile}/{self.controller}"
        return base if self.person == 0 else f"{base}/p{self.person}"


def run_time_limit(spec: RunSpec, ctx: dict[str, Any]) -> float:
    """Seconds a run may last: ``--timeout`` when given, else the run's own (``scenario.timeout_s``: recorded walks),
    else ``sim.mission_timeout_s`` (``ctx["timeout"]``)."""
    own = spec.scenario.get("timeout_s")
    return float(ctx["timeout"] if ctx.get("timeout_given") or own is None else own)


def failed_run(spec: RunSpec, exc: Exception) -> dict[str, Any]:
    """The result of a run that raised (one failed run does not stop the others)."""
    return {"map": spec.map, "profile": spec.profile, "controller": spec.controller, "error": f"{type(exc).__name__}: {exc}"}


def controller_overrides(controller: str) -> dict[str, str]:
    """The controller settings of a run with this law (the real stack's env and --in-process)."""
    out = {"law": controller}
    if controller == "baseline":  # it does not use the classifier: without a fresh confidence it still steers (λ = 1)
        out["safe_behaviour"] = "max_lambda"
    return out


def plan_specs(maps: Sequence[str], settings: Any, *, profiles: Sequence[str] | None = None,
               controllers: Sequence[str] | None = None, seed: int = 0, people: int = 1, start: Any = None,
               goal: Any = None, wrong_goal: Any = None, scenario: str | None = None) -> list[RunSpec]:  # fmt: skip
    """The runs of a demo, in order: per map, per person k (seed + k), per profile, per controller.

    ``profiles`` None = the five defaults plus the map's extra demo profiles
    (:data:`shared.sim.scenario.DEMO_EXTRA_PROFILES`); given = exactly those. ``start`` ([x, y, θ]),
    ``goal`` and ``wrong_goal`` ([x, y] or a place name) override the map's demo scenario
    (:data:`shared.sim.scenario.DEMO_SCENARIOS`). ``scenario`` (``crossing``, ``crowd``) puts other people in
    the world (:func:`shared.sim.scenario.scenario_pedestrians`); its defaults are :data:`SCENARIO_PROFILES`
    × :data:`SCENARIO_CONTROLLERS`. Raises :class:`DemoError`."""
    from shared.sim.profiles import load_profiles
    from shared.sim.scenario import DEMO_EXTRA_PROFILES, DEMO_SCENARIOS, ScenarioError, scenario_pedestrians

    chosen = list(profiles) if profiles is not None else None
    if scenario is not None and chosen is None:
        chosen = list(SCENARIO_PROFILES)
    profs = chosen or list(DEFAULT_PROFILES)
    ctrls = list(controllers) if controllers is not None else list(SCENARIO_CONTROLLERS if scenario else DEFAULT_CONTROLLERS)
    known = load_profiles(settings)
    for p in profs:
        if p not in known:
            raise DemoError(f"unknown profile {p!r}; known: {', '.join(sorted(known))} (add one in settings.sim.profiles)")
    _check_controllers(ctrls)
    people = int(people)
    if not 1 <= people <= MAX_PEOPLE:
        raise DemoError(f"--people must be 1 … {MAX_PEOPLE}, got {people}")
    specs = []
    for map_name in maps:
        base = dict(DEMO_SCENARIOS.get(map_name, {}))
        extra = [p for p in DEMO_EXTRA_PROFILES.get(map_name, []) if chosen is None and p not in profs]
        for k, v in (("start", start), ("goal", goal), ("wrong_goal", wrong_goal)):
            if v is not None:
                base[k] = v
        if "start" not in base or "goal" not in base:
            raise DemoError(f"map {map_name!r} has no demo scenario: give --start x,y,theta and --goal")
        for p in extra:
            if p not in known:
                raise DemoError(f"map {map_name!r}: demo profile {p!r} is not defined; known: {', '.join(sorted(known))}")
        for k in range(people):
            peds: list[dict[str, Any]] = []
            if scenario is not None:
                try:
                    peds = scenario_pedestrians(scenario, map_name, k, seed)
                except ScenarioError as exc:
                    raise DemoError(str(exc)) from None
            for prof in profs + extra:
                for ctrl in ctrls:
                    sc = {"map": map_name, "profile": prof, "seed": seed + k, "start_delay_s": 0.5, **base}
                    if peds:
                        sc["pedestrians"] = peds
                    specs.append(RunSpec(map_name, prof, ctrl, sc, index=len(specs), person=k))
    return specs


def _check_controllers(ctrls: Sequence[str]) -> None:
    for c in ctrls:
        if c not in CONTROLLERS:
            raise DemoError(f"unknown controller {c!r}; choose from {', '.join(CONTROLLERS)}")


def walking_alone_s(settings: Any, scenario: dict[str, Any], fmap: Any, *, cap_s: float) -> float | None:
    """Seconds the scenario's person takes to their goal with no guidance (no torque: ``controller.law=unguided``'s
    world, simulated in process: :func:`shared.sim.scenario.run_offline`) — the goal within
    ``controller.goal_tolerance_m``, or standing arrived at the end of their path; None if neither within ``cap_s``."""
    from shared.settings import SimScenario
    from shared.sim.scenario import SimWorld, run_offline

    world = SimWorld(settings, SimScenario(**scenario), fmap=fmap)
    tr = run_offline(world, cap_s + scenario.get("start_delay_s", 0.0), dt=1.0 / settings.sim.rate_hz)
    if world.goal_reached_t is not None:
        return float(world.goal_reached_t)
    if world.started and world.person.arrived and world.person.v == 0.0 and len(tr.t):
        return float(tr.t[-1] - world.t_start)
    return None


def plan_track_specs(map_name: str, files: Sequence[str], settings: Any, *,
                     controllers: Sequence[str] = DEFAULT_CONTROLLERS,
                     skipped: list[dict[str, str]] | None = None) -> list[RunSpec]:  # fmt: skip
    """Closed loop with recorded people: per track file (``t,x,y``) and controller a run of the ``track`` profile —
    the person walks the recorded path as their own intention (:func:`shared.sim.intent.recorded_path`: smoothed, and
    moved off the walls by the walker's body where the person came closer) from its first point, heading along it,
    to its last point, which is also the mission's goal; person k = the k-th file; the run's time limit is
    ``sim.track_time_factor`` × the time the same person takes to their goal alone (:func:`walking_alone_s`, in the
    same world, no torque; ``scenario.alone_s``), at least ``sim.mission_timeout_s`` (× the walk's length ÷ the
    person's speed if alone they do not get there). A walk the walker cannot make —
    its start and end not joined on the roadmap its body fits (``sim.replan_clearance_m``: the person walked out of
    a nook a walker does not fit through) — is planned for no controller and listed in ``skipped`` (file, reason).
    Raises :class:`DemoError`."""
    import numpy as np

    from shared.behaviour.tracks import TrackError, read_track_csv
    from shared.maps.loading import load_map
    from shared.planning.paths import get_prm
    from shared.planning.prm import PRMError
    from shared.sim.intent import recorded_path
    from shared.sim.profiles import ProfileError, get_profile

    ctrls = list(controllers)
    _check_controllers(ctrls)
    try:
        fmap = load_map(map_name)
        prof = get_profile("track", settings)
    except (ProfileError, ValueError) as exc:
        raise DemoError(str(exc)) from None
    w = settings.walker
    free = fmap.inflated_free_space(w.body_radius_m + w.body_offset_m + prof.wall_margin_m)
    specs: list[RunSpec] = []
    for k, f in enumerate(files):
        try:
            _t, x, y = read_track_csv(f)
            path = recorded_path(np.column_stack([x, y]), free=free)  # what the track person walks (shared.sim.intent)
        except (TrackError, ProfileError) as exc:
            raise DemoError(str(exc)) from None
        pts = np.column_stack([path.x, path.y])
        if settings.sim.replan_clearance_m > 0:
            try:
                get_prm(fmap, clearance=settings.sim.replan_clearance_m).shortest_path(pts[0], pts[-1])
            except PRMError as exc:
                if skipped is not None:
                    skipped.append({"file": str(f), "reason": f"the walker does not fit from start to end: {exc}"})
                continue
        if len(pts) > MAX_TRACK_POINTS:
            pts = pts[np.linspace(0, len(pts) - 1, MAX_TRACK_POINTS).round().astype(int)]
        j = min(len(path.s) - 1, int(np.searchsorted(path.s, 0.5)))  # heading: towards the path 0.5 m on
        th0 = float(np.arctan2(path.y[j] - path.y[0], path.x[j] - path.x[0]))
        sc = {"map": map_name, "profile": "track", "seed": k, "start_delay_s": 0.5,
              "start": [float(pts[0, 0]), float(pts[0, 1]), th0],
              "goal": [float(pts[-1, 0]), float(pts[-1, 1])],
              "track": [[round(float(a), 4), round(float(b), 4)] for a, b in pts], "track_file": str(f)}  # fmt: skip
        by_length = settings.sim.track_time_factor * float(path.s[-1]) / prof.speed_mps
        # alone, they get the factor times the length-based limit before they count as not getting there
        alone = walking_alone_s(settings, sc, fmap, cap_s=settings.sim.track_time_factor * max(by_length, 1.0))
        sc["alone_s"] = None if alone is None else round(alone, 2)
        own = by_length if alone is None else settings.sim.track_time_factor * alone
        sc["timeout_s"] = round(max(settings.sim.mission_timeout_s, own), 1)
        for ctrl in ctrls:
            specs.append(RunSpec(map_name, "track", ctrl, sc, index=len(specs), person=k))
    return specs
