"""Simulated people's profiles: data, merged from ``shared/data/people.json``, then
``settings.sim.profiles_file``, then ``settings.sim.profiles`` (name → parameters, merged over a same-named
profile). The bundled ones: ``diligent`` (the planned route), ``alternative`` (another human-like path to the same
goal: a different roadmap seed and clearance), ``rough`` (the route with heading noise and drift), ``deviating``
(a wrong exit at the intersection, yielding), ``forcing`` (a wrong exit, opposing every correction), ``reckless``
(forcing, towards a place of its own beyond a danger zone: the Povo 2 atrium's north passage up the stairs) and
``track`` (a recorded person's own walk, :func:`shared.sim.intent.recorded_path`). The person model that uses them
is :mod:`shared.sim.people`."""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from importlib import resources
from pathlib import Path
from typing import Any, Literal

Intent = Literal["route", "alternative", "wrong_exit", "track"]
INTENTS = ("route", "alternative", "wrong_exit", "track")


class ProfileError(ValueError):
    """A person profile is unknown or has invalid parameters."""


@dataclass(frozen=True)
class Profile:
    name: str
    description: str = ""
    intent: Intent = "route"
    speed_mps: float = 0.6
    accel_mps2: float = 0.5
    lookahead_m: float = 1.2
    kp_nm_per_rad: float = 8.0
    kd_nms_per_rad: float = 1.0
    max_effort_nm: float = 5.0
    yielding: float = 0.8
    forcing: float = 0.0
    feel_nm: float = 2.0
    convince_s: float = 1.5
    heading_noise_rad: float = 0.0
    noise_tau_s: float = 1.0
    drift_rad: float = 0.0
    alt_seed: int = 11
    alt_clearance_m: float = 0.6
    wrong_goal: str | None = None  # a place name: this person's wrong exit (over the scenario's)
    rejoin_m: float = 1.0  # intent "track": pushed farther than this off their own path, they plan their way back to it
    stop_m: float = 0.8
    wall_margin_m: float = 0.12
    wall_look_m: float = 1.0
    back_after_s: float = 1.0  # held still by a wall (not at their end) this long, they pull the walker back ...
    back_m: float = 0.4  # ... this far (0 = never), wheels the other way round, at back_speed_mps
    back_speed_mps: float = 0.2

    def __post_init__(self) -> None:
        if self.intent not in INTENTS:
            raise ProfileError(f"profile {self.name!r}: intent {self.intent!r} is not one of {', '.join(INTENTS)}")
        if not 0.0 <= self.yielding <= 1.0:
            raise ProfileError(f"profile {self.name!r}: yielding must be in [0, 1], got {self.yielding}")
        for f in ("speed_mps", "lookahead_m", "max_effort_nm", "feel_nm", "convince_s", "noise_tau_s", "accel_mps2"):
            if not getattr(self, f) > 0:
                raise ProfileError(f"profile {self.name!r}: {f} must be > 0, got {getattr(self, f)}")
        if self.back_m < 0 or self.back_after_s < 0 or self.back_speed_mps <= 0:
            raise ProfileError(f"profile {self.name!r}: back_m and back_after_s must be >= 0, back_speed_mps > 0")
        if self.forcing < 0 or self.kp_nm_per_rad < 0 or self.kd_nms_per_rad < 0 or self.heading_noise_rad < 0:
            raise ProfileError(f"profile {self.name!r}: forcing, gains and noise must be >= 0")

    @classmethod
    def from_dict(cls, name: str, d: Mapping[str, Any]) -> Profile:
        known = {f.name for f in fields(cls)}
        bad = sorted(set(d) - known)
        if bad:
            raise ProfileError(f"profile {name!r}: unknown parameter(s) {', '.join(bad)}; "
                               f"known: {', '.join(sorted(known - {'name'}))}")
        try:
            return cls(name=name, **{k: v for k, v in d.items() if k != "name"})
        except TypeError as exc:
            raise ProfileError(f"profile {name!r}: {exc}") from None

    def as_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def bundled_profiles_path() -> Path:
    return Path(str(resources.files("shared") / "data" / "people.json"))


def _read_profiles_file(path: str | Path) -> dict[str, dict[str, Any]]:
    from shared.settings import read_config_file

    data = read_config_file(path)
    prof = data.get("profiles", data)
    if not isinstance(prof, dict) or not all(isinstance(v, dict) for v in prof.values()):
        raise ProfileError(f"{path}: expected a mapping 'profiles' of name -> parameters")
    return prof


def load_profiles(settings: Any = None) -> dict[str, Profile]:
    """All profiles: the bundled file, then ``sim.profiles_file``, then ``sim.profiles``."""
    if settings is None:
        from shared.settings import get_settings

        settings = get_settings()
    raw: dict[str, dict[str, Any]] = {}
    with open(bundled_profiles_path(), encoding="utf-8") as fh:
        raw.update(json.load(fh)["profiles"])
    layers = []
    if settings.sim.profiles_file:
        layers.append(_read_profiles_file(settings.sim.profiles_file))
    layers.append(settings.sim.profiles)
    for layer in layers:
        for name, params in layer.items():
            raw[name] = {**raw.get(name, {}), **params}
    return {n: Profile.from_dict(n, p) for n, p in raw.items()}


def get_profile(name: str, settings: Any = None) -> Profile:
    profs = load_profiles(settings)
    if name not in profs:
        raise ProfileError(f"unknown person profile {name!r}; known: {', '.join(sorted(profs))} "
                           "(add one in settings.sim.profiles)")
    return profs[name]


def with_yielding(profile: Profile, yielding: float | None) -> Profile:
    return profile if yielding is None else replace(profile, yielding=yielding)
