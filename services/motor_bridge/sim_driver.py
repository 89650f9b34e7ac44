"""The full ``sim`` motor driver: walker + simulated person + floor camera + walls.

Registered as ``register_driver("sim", factory)`` when imported (the motor bridge imports
this module for ``motor.driver = sim``). The scenario comes from settings — nothing on the
bus: ``sim.scenario`` (env ``HUMANAV_SIM__SCENARIO`` as JSON, e.g.
``{"map": "cross", "start": [1.5, 10, 0], "goal": [10, 18], "profile": "deviating",
"wrong_goal": [18, 10]}``). Without a scenario the driver is the minimal straight-push
simulator :class:`KinematicSimDriver`.

Each bridge tick (``dt`` of wall time, typically 10 ms) is integrated in sub-steps of at
most ``1 / sim.rate_hz``; the applied torque is held over the tick. The reading carries the
rear-wheel odometry of the tick, the front wheels, the person's steering effort (what the
handle sensors would measure), the camera's marker sightings, the ground truth (published
on ``sim/person``), the world's other people (``sim/pedestrians``, every ``1 / sim.pedestrian_rate_hz``),
a simulated laser scan when ``sim.laser_rate_hz`` > 0 (``scan``) and the events of
:class:`shared.sim.scenario.SimWorld` (``start``, ``collision``, ``pedestrian``, ``goal``, ``stop`` on
``sim/event``).
"""

from __future__ import annotations

import logging
import math

from services.motor_bridge.drivers import Driver, MarkerSighting, Reading, register_driver
from shared.settings import Settings
from shared.sim.scenario import SimWorld
from shared.sim.walker_model import Walker, WalkerParams, WalkerState

log = logging.getLogger("humanav.motor-bridge.sim")


class KinematicSimDriver:
    """Minimal simulated walker: pushed straight at ``sim.speed_mps``, no person effort."""

    name = "sim"

    def __init__(self, settings: Settings) -> None:
        w = settings.walker
        self.walker = Walker(
            WalkerParams(
                wheelbase_m=w.wheelbase_m, track_m=w.track_m, rear_track_m=w.rear_track_m,
                rear_wheel_radius_m=w.rear_wheel_radius_m, ticks_per_rev=w.encoder_ticks_per_rev,
                alpha_limit_rad=w.alpha_limit_rad, inertia=w.steer_inertia, friction=w.steer_friction,
                encoder_sigma=settings.sim.encoder_sigma,
            ),
            seed=settings.sim.seed,
        )  # fmt: skip
        self.speed = settings.sim.speed_mps

    def step(self, dt: float, torque_left_nm: float, torque_right_nm: float) -> Reading:
        st = self.walker.step(dt, self.speed, torque_left_nm, torque_right_nm, 0.0, 0.0)
        s = self.walker.state
        return Reading(
            st.d_left_m, st.d_right_m, st.ticks_left, st.ticks_right,
            s.alpha_l, s.alpha_r, s.rate_l, s.rate_r, 0.0, 0.0, truth=WalkerState(**vars(s)),
        )  # fmt: skip

    def apply(self, torque_left_nm: float, torque_right_nm: float) -> None:
        pass  # torques act through step(); nothing is energised between steps in simulation

    def close(self) -> None:
        pass


class SimDriver:
    name = "sim"

    def __init__(self, settings: Settings) -> None:
        sc = settings.sim.scenario
        if sc is None:
            raise ValueError("SimDriver needs settings.sim.scenario (HUMANAV_SIM__SCENARIO)")
        self.world = SimWorld(settings, sc)
        self.profile = self.world.profile.name
        self.sub_dt = 1.0 / settings.sim.rate_hz
        sim = settings.sim
        self.ped_period = 1.0 / sim.pedestrian_rate_hz
        self.laser_period = 1.0 / sim.laser_rate_hz if sim.laser_rate_hz > 0 else None
        self._next_ped = 0.0
        self._next_laser = 0.0
        self._laser_segments = None
        self._laser_rng = None
        if self.laser_period is not None:
            import numpy as np

            from shared.planning.free_space import free_space_checker

            self._laser_segments = free_space_checker(self.world.fmap, 0.0).segments
            self._laser_rng = np.random.default_rng(sim.seed + 4242)
        s = self.world.state
        log.info("sim scenario: map %s, profile %s, start (%.2f, %.2f, %.2f), goal (%.2f, %.2f), person's goal (%.2f, %.2f)",
                 self.world.fmap.name, self.profile, s.x, s.y, s.theta, *self.world.goal, *self.world.person.goal)  # fmt: skip

    def step(self, dt: float, torque_left_nm: float, torque_right_nm: float) -> Reading:
        n = max(1, math.ceil(dt / self.sub_dt - 1e-9))
        h = dt / n
        dl = dr = 0.0
        markers: list[MarkerSighting] = []
        events: list[tuple[str, str]] = []
        r = None
        for _ in range(n):
            r = self.world.step(h, torque_left_nm, torque_right_nm)
            dl += r.walker.d_left_m
            dr += r.walker.d_right_m
            markers.extend(MarkerSighting(m.marker_id, m.dx_m, m.dy_m, m.dtheta_rad, m.sigma_m, m.sigma_rad)
                           for m in r.sightings)  # fmt: skip
            events.extend(r.events)
        assert r is not None
        s = self.world.state
        w = self.world
        peds = None
        if len(w.crowd) and w.t >= self._next_ped:
            self._next_ped = w.t + self.ped_period
            roles = {p.id: p.role for p in w.crowd.pedestrians}
            peds = [(q.id, q.x, q.y, q.vx, q.vy, q.radius, roles.get(q.id, "crossing")) for q in w.peds]
        scan = None
        if self.laser_period is not None and w.t >= self._next_laser:
            from shared.sim.range_sensor import simulate_scan

            self._next_laser = w.t + self.laser_period
            sim = w.settings.sim
            ang, rng = simulate_scan(self._laser_segments, w.peds, (s.x, s.y, s.theta), beams=sim.laser_beams,
                                     fov_rad=sim.laser_fov_rad, range_m=sim.laser_range_m, sigma_m=sim.laser_sigma_m,
                                     offset_m=sim.laser_offset_m, rng=self._laser_rng)  # fmt: skip
            scan = ([float(a) for a in ang], [float(v) for v in rng], sim.laser_range_m, sim.laser_offset_m)
        return Reading(
            d_left_m=dl, d_right_m=dr, ticks_left=r.walker.ticks_left, ticks_right=r.walker.ticks_right,
            alpha_left_rad=s.alpha_l, alpha_right_rad=s.alpha_r, rate_left_rps=s.rate_l, rate_right_rps=s.rate_r,
            effort_left_nm=r.act.effort_l, effort_right_nm=r.act.effort_r, markers=markers,
            truth=WalkerState(**vars(s)), events=events, pedestrians=peds, sim_t=w.t - w.t_start, scan=scan,
        )  # fmt: skip

    def close(self) -> None:
        w = self.world
        log.info("sim done: t=%.1f s, collisions %d, goal %s, camera frames %d, sightings %d",
                 w.t, w.collisions, "reached" if w.goal_reached_t is not None else "not reached", w.camera.frames,
                 w.camera.seen)  # fmt: skip


def make_sim_driver(settings: Settings) -> Driver:
    """The full simulator for a scenario, else the straight-push simulator."""
    if settings.sim.scenario is None:
        return KinematicSimDriver(settings)
    return SimDriver(settings)


register_driver("sim", make_sim_driver)
