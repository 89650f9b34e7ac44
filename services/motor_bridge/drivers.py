"""Motor-bridge drivers: the only code that touches actuators.

A :class:`Driver` is stepped at the bridge rate with the torque to apply to each front
wheel (already validated and saturated by the bridge) and returns a :class:`Reading`.

This module holds the registry (:func:`register_driver`, :func:`make_driver`) and the drivers that
need nothing else; registration is one-way — a driver module imports this one and registers itself:

- ``null``: moves nothing, reports a walker standing still (logs what it would apply).
- ``sim``: the walker simulators of :mod:`services.motor_bridge.sim_driver`, registered when that
  module is imported (the motor bridge imports it for ``motor.driver = sim``).
- ``hardware``: the place for the real walker's driver. Implement :class:`Driver` for the
  FriWalk's motor controller (serial device ``motor.hardware_device``) in a module and
  register it with :func:`register_driver("hardware", factory)`; see deploy/README.md.
- ``package.module:factory``: any other driver, imported by the motor bridge (:func:`import_driver`) — what
  ``Harness.start("motor-bridge", driver=MyDriver)`` sets (docs/testing-against-the-bus.md).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

from shared.settings import Settings
from shared.sim.walker_model import WalkerState

log = logging.getLogger("humanav.motor-bridge.driver")


@dataclass
class MarkerSighting:
    marker_id: int
    dx_m: float
    dy_m: float
    dtheta_rad: float
    sigma_m: float = 0.03
    sigma_rad: float = 0.03


@dataclass
class Reading:
    d_left_m: float
    d_right_m: float
    ticks_left: int
    ticks_right: int
    alpha_left_rad: float
    alpha_right_rad: float
    rate_left_rps: float
    rate_right_rps: float
    effort_left_nm: float | None = None
    effort_right_nm: float | None = None
    markers: list[MarkerSighting] = field(default_factory=list)
    truth: WalkerState | None = None  # ground truth, simulation only
    events: list[tuple[str, str]] = field(default_factory=list)  # (kind, detail), simulation only
    # the world's other people now (id, x, y, vx, vy, radius, role) and its time since the person started; simulation only
    pedestrians: list[tuple[str, float, float, float, float, float, str]] | None = None
    sim_t: float = 0.0
    scan: tuple[list[float], list[float], float, float] | None = None  # (angles, ranges, range max, offset) of a laser


class Driver(Protocol):
    name: str

    def step(self, dt: float, torque_left_nm: float, torque_right_nm: float) -> Reading: ...

    def apply(self, torque_left_nm: float, torque_right_nm: float) -> None:
        """Command these torques now, between steps (the watchdog uses it to zero at once)."""
        ...

    def close(self) -> None: ...


class NullDriver:
    """Moves nothing. The walker stands still; applied torques are only logged (debug)."""

    name = "null"

    def __init__(self, settings: Settings) -> None:
        self._ticks = 0

    def step(self, dt: float, torque_left_nm: float, torque_right_nm: float) -> Reading:
        if torque_left_nm or torque_right_nm:
            log.debug("null driver: would apply %.3f / %.3f N·m", torque_left_nm, torque_right_nm)
        return Reading(0.0, 0.0, 0, 0, 0.0, 0.0, 0.0, 0.0, None, None)

    def apply(self, torque_left_nm: float, torque_right_nm: float) -> None:
        pass

    def close(self) -> None:
        pass


class HardwareDriverMissing(RuntimeError):
    pass


def _hardware(settings: Settings) -> Driver:
    raise HardwareDriverMissing(
        "no hardware driver is registered: implement shared Driver for the walker's motor controller"
        f" (device {settings.motor.hardware_device}) and call register_driver('hardware', factory);"
        " see deploy/README.md 'Plugging the real motor driver'"
    )


_FACTORIES: dict[str, Callable[[Settings], Driver]] = {
    "null": NullDriver,
    "hardware": _hardware,
}


def register_driver(name: str, factory: Callable[[Settings], Driver]) -> None:
    """Make ``factory(settings)`` the driver named ``name`` (``motor.driver = name``), in this process."""
    _FACTORIES[name] = factory


def import_driver(spec: str) -> Callable[[Settings], Driver]:
    """``package.module:factory`` (a class or function taking the settings) → the factory, imported and
    registered under ``spec``: ``motor.driver = "mypkg.drivers:MyDriver"`` needs no registration code."""
    import importlib

    mod_name, _, attr = spec.partition(":")
    try:
        obj: object = importlib.import_module(mod_name)
        for part in attr.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"motor driver {spec!r}: cannot import it ({type(exc).__name__}: {exc}); the module must be"
                         " importable by the motor-bridge process (installed, or on its PYTHONPATH)") from exc
    if not callable(obj):
        raise ValueError(f"motor driver {spec!r} is not callable (a Driver class or a factory(settings) -> Driver)")
    register_driver(spec, obj)  # type: ignore[arg-type]
    return obj  # type: ignore[return-value]


def make_driver(settings: Settings) -> Driver:
    """The registered driver named ``motor.driver`` (or ``package.module:factory``, imported), built from the settings."""
    name = settings.motor.driver
    try:
        factory = _FACTORIES[name]
    except KeyError:
        if ":" in name:
            factory = import_driver(name)
        else:
            hint = " (importing services.motor_bridge.sim_driver registers 'sim')" if name == "sim" else ""
            raise ValueError(f"unknown motor driver {name!r}; known: {', '.join(_FACTORIES)}{hint}"
                             " (or give 'package.module:factory')") from None
    return factory(settings)
