"""Perception sources: plug-ins that turn what a sensor reports into detections (like the motor-bridge drivers).

A source is built by a factory registered with :func:`register_source` (``perception.source`` names it);
the perception service calls ``setup(bus, counters)`` once (the source subscribes to what it reads) and
``poll(now)`` at ``perception.rate_hz``: the detections of the frames that arrived since the last call
(map frame, :class:`shared.guidance.tracking.Detection`), ``[]`` for a frame in which nobody was seen,
``None`` when no new frame arrived (tracks then only age).

Built in:

- ``sim`` — the simulated world's other people (``sim/pedestrians``, the sim driver's ground truth) seen by
  a simulated range sensor on the walker (:class:`shared.sim.range_sensor.RangeSensor`: range, field of
  view, noise, dropouts, occlusion by the walls of ``maps.active`` and by nearer people) from the walker's
  true pose (``sim/person``), placed in the map through the localiser's ``pose`` (as a real sensor's would be).
- ``scan`` — planar laser scans on ``scan`` (:class:`shared.bus.messages.LaserScan`: a LiDAR driver, or the
  sim driver's laser with ``sim.laser_rate_hz`` > 0) → points in the map through ``pose`` → points on the
  map's walls dropped → clusters → people (:func:`shared.guidance.tracking.scan_detections`).
- ``none`` — sees nothing (no obstacles are ever published).

A real LiDAR plugs in either as a driver process publishing ``LaserScan`` on ``scan`` (the ``scan`` source
does the rest) or as its own source: ``register_source("my-lidar", factory)`` in a module imported by a
``perception`` target of its own (``humanav run perception --target my_module:Perception``).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any, Protocol

from shared.bus.messages import LaserScan, PersonState, Pose, SimPedestrians
from shared.guidance.tracking import Detection, ScanParams, relative_detections, scan_detections

FRESH_S = 0.5  # inputs older than this (receive time) are not used


class Source(Protocol):
    name: str

    def setup(self, bus: Any, counters: Any) -> None: ...

    def poll(self, now: float) -> list[Detection] | None: ...


class _Latest:
    """The latest message of a key and when it arrived (thread-safe)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.msg: Any = None
        self.t = -1e18
        self.n = 0

    def put(self, m: Any) -> None:
        with self.lock:
            self.msg, self.t = m, time.monotonic()
            self.n += 1

    def get(self, now: float) -> Any:
        with self.lock:
            return self.msg if now - self.t <= FRESH_S else None


class NoSource:
    name = "none"

    def setup(self, bus: Any, counters: Any) -> None:
        pass

    def poll(self, now: float) -> list[Detection] | None:
        return None


class SimSource:
    """The simulated range sensor on the simulated world's other people (see module docstring)."""

    name = "sim"

    def __init__(self, settings: Any, walls: Any) -> None:
        from shared.sim.range_sensor import RangeSensor, RangeSensorParams

        p = settings.perception
        self.sensor = RangeSensor(RangeSensorParams.from_settings(p), walls, seed=p.seed)
        self.radius, self.sigma = p.person_radius_m, max(p.sigma_m, 0.02)
        self.peds, self.truth, self.pose = _Latest(), _Latest(), _Latest()
        self.counters: Any = None

    def setup(self, bus: Any, counters: Any) -> None:
        k = bus.keys
        self.counters = counters
        bus.subscribe(k.sim_pedestrians, SimPedestrians, self.peds.put)
        bus.subscribe(k.sim_person, PersonState, self.truth.put)
        bus.subscribe(k.pose, Pose, self.pose.put)

    def poll(self, now: float) -> list[Detection] | None:
        truth, pose = self.truth.get(now), self.pose.get(now)
        if truth is None or pose is None:
            return None
        peds = self.peds.get(now)
        people = [] if peds is None else [_Ped(*v) for v in zip(peds.ids, peds.x_m, peds.y_m, peds.radius_m, strict=True)]
        meas = self.sensor.detect(truth.x_m, truth.y_m, truth.theta_rad, people)
        return relative_detections([(dx, dy) for _id, dx, dy in meas], (pose.x_m, pose.y_m, pose.theta_rad),
                                   offset=self.sensor.p.offset_m, radius=self.radius, sigma=self.sigma)  # fmt: skip


class _Ped:
    __slots__ = ("id", "x", "y", "radius")

    def __init__(self, pid: str, x: float, y: float, radius: float) -> None:
        self.id, self.x, self.y, self.radius = pid, x, y, radius


class ScanSource:
    """Laser scans on ``scan`` → clusters → detections (see module docstring)."""

    name = "scan"

    def __init__(self, settings: Any, walls: Any) -> None:
        self.params = ScanParams.from_settings(settings.perception)
        self.walls = walls
        self.scan, self.pose = _Latest(), _Latest()
        self._seen = 0
        self.counters: Any = None

    def setup(self, bus: Any, counters: Any) -> None:
        self.counters = counters
        bus.subscribe(bus.keys.scan, LaserScan, self.scan.put)
        bus.subscribe(bus.keys.pose, Pose, self.pose.put)

    def poll(self, now: float) -> list[Detection] | None:
        with self.scan.lock:
            n, sc = self.scan.n, self.scan.msg if now - self.scan.t <= FRESH_S else None
        pose = self.pose.get(now)
        if sc is None or n == self._seen or pose is None:
            return None
        self._seen = n
        dets, wide = scan_detections(sc.angles_rad, sc.ranges_m, sc.range_min_m, sc.range_max_m,
                                     (pose.x_m, pose.y_m, pose.theta_rad),
                                     (sc.sensor_x_m, sc.sensor_y_m, sc.sensor_theta_rad), self.params, self.walls)  # fmt: skip
        if wide and self.counters is not None:
            self.counters.inc("scan.wide_clusters", wide)
        return dets


_FACTORIES: dict[str, Callable[[Any, Any], Source]] = {"sim": SimSource, "scan": ScanSource, "none": lambda s, w: NoSource()}


def register_source(name: str, factory: Callable[[Any, Any], Source]) -> None:
    """``factory(settings, walls)`` → a :class:`Source`; ``walls`` is a WallCheck of ``maps.active`` or None."""
    _FACTORIES[name] = factory


def make_source(settings: Any, walls: Any) -> Source:
    name = settings.perception.source
    try:
        factory = _FACTORIES[name]
    except KeyError:
        raise ValueError(f"unknown perception source {name!r}; known: {', '.join(sorted(_FACTORIES))}") from None
    return factory(settings, walls)
