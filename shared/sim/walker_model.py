"""Walker model: a FriWalk-like rollator (rear-axle unicycle, two steerable front wheels).

State: rear-axle midpoint (x, y), heading θ, front wheel angles α_l, α_r and rates.
Kinematics (paper eq. 1): ẋ = v cos θ, ẏ = v sin θ, θ̇ = ω with ω = v·tan(α_c)/L, where α_c
is the equivalent central (bicycle) steering angle of the two front wheels.
Front wheel dynamics per wheel: J·α̈ = τ_motor + τ_person − c·α̇, clamped to ±α_max.
The person sets the forward speed v. Rear wheels are passive: their encoders report the
travel of each rear wheel, v ∓ ω·T_r/2, quantised to encoder ticks with noise.

Walls (:class:`Walls`): the walker's footprint is a circle of radius ``body_radius_m``
centred ``body_offset_m`` ahead of the rear axle. Each step the swept segment of that
centre is checked against the map's free space shrunk by the radius; a step that would
leave it is cut at the last free point (bisection), the walker stops there (v = 0, the
rear wheels do not turn) and :attr:`WalkerStep.collided` is set — never tunnelled through.
:meth:`Walker.from_settings` builds the model from ``settings.walker`` / ``settings.sim``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry import LineString, Point

from shared.common.angles import wrap
from shared.guidance.kinematics import central_angle, max_curvature


@dataclass
class WalkerParams:
    wheelbase_m: float = 0.6
    track_m: float = 0.5
    rear_track_m: float = 0.55
    rear_wheel_radius_m: float = 0.1
    ticks_per_rev: int = 4096
    alpha_limit_rad: float = 1.2
    inertia: float = 0.05
    friction: float = 0.5
    encoder_sigma: float = 0.0
    body_radius_m: float = 0.33
    body_offset_m: float = 0.3


@dataclass
class WalkerState:
    x: float = 0.0
    y: float = 0.0
    theta: float = 0.0
    alpha_l: float = 0.0
    alpha_r: float = 0.0
    rate_l: float = 0.0
    rate_r: float = 0.0
    v: float = 0.0
    omega: float = 0.0


@dataclass
class WalkerStep:
    d_left_m: float
    d_right_m: float
    ticks_left: int
    ticks_right: int
    collided: bool = False


class Walls:
    """Collision geometry: the free space of a map shrunk by the walker's footprint radius — round at the walls'
    corners (the footprint is a circle: a contact is the circle touching a wall, the same distance
    :meth:`clearance` measures)."""

    def __init__(self, free_space: object, body_radius_m: float) -> None:
        g = free_space.buffer(-body_radius_m, quad_segs=16)  # type: ignore[attr-defined]
        shapely.prepare(g)
        self.free = g
        self.radius = body_radius_m
        self._edges = free_space.boundary  # type: ignore[attr-defined]
        shapely.prepare(self._edges)

    @classmethod
    def from_map(cls, fmap: object, body_radius_m: float) -> Walls:
        return cls(fmap.free_space, body_radius_m)  # type: ignore[attr-defined]

    def point_free(self, x: float, y: float) -> bool:
        return bool(self.free.covers(Point(x, y)))

    def clearance(self, x: float, y: float) -> float:
        """Distance from the footprint centre to the nearest wall minus the footprint radius."""
        return float(self._edges.distance(Point(x, y))) - self.radius

    def free_fraction(self, x0: float, y0: float, x1: float, y1: float) -> float:
        """Largest t ∈ [0, 1] such that the segment from p0 to p0 + t·(p1 − p0) stays free (1.0 = all of it)."""
        if (x0, y0) == (x1, y1):
            return 1.0 if self.point_free(x1, y1) else 0.0
        if self.free.covers(LineString([(x0, y0), (x1, y1)])):
            return 1.0
        if not self.point_free(x0, y0):
            # already touching (e.g. started against a wall): allow moves that increase the clearance
            return 1.0 if self.clearance(x1, y1) > self.clearance(x0, y0) + 1e-9 else 0.0
        lo, hi = 0.0, 1.0
        for _ in range(12):
            mid = 0.5 * (lo + hi)
            if self.free.covers(LineString([(x0, y0), (x0 + mid * (x1 - x0), y0 + mid * (y1 - y0))])):
                lo = mid
            else:
                hi = mid
        return lo


@dataclass
class Walker:
    params: WalkerParams = field(default_factory=WalkerParams)
    state: WalkerState = field(default_factory=WalkerState)
    seed: int = 0

    walls: Walls | None = None

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng(self.seed)
        p = self.params
        self.kappa_max = max_curvature(p.alpha_limit_rad, p.wheelbase_m, p.track_m)  # wheels past Ackermann: no tighter
        self._ticks = [0, 0]
        self._tick_frac = [0.0, 0.0]

    @classmethod
    def from_settings(cls, settings: object, *, state: WalkerState | None = None, walls: Walls | None = None,
                      seed: int | None = None) -> Walker:
        w, sim = settings.walker, settings.sim  # type: ignore[attr-defined]
        params = WalkerParams(
            wheelbase_m=w.wheelbase_m, track_m=w.track_m, rear_track_m=w.rear_track_m,
            rear_wheel_radius_m=w.rear_wheel_radius_m, ticks_per_rev=w.encoder_ticks_per_rev,
            alpha_limit_rad=w.alpha_limit_rad, inertia=w.steer_inertia, friction=w.steer_friction,
            encoder_sigma=sim.encoder_sigma, body_radius_m=w.body_radius_m, body_offset_m=w.body_offset_m,
        )  # fmt: skip
        return cls(params, state or WalkerState(), sim.seed if seed is None else seed, walls)

    def body_centre(self, x: float | None = None, y: float | None = None, theta: float | None = None) -> tuple[float, float]:
        s, off = self.state, self.params.body_offset_m
        x = s.x if x is None else x
        y = s.y if y is None else y
        th = s.theta if theta is None else theta
        return x + off * math.cos(th), y + off * math.sin(th)

    def central_angle(self) -> float:
        p = self.params
        return central_angle(self.state.alpha_l, self.state.alpha_r, p.wheelbase_m, p.track_m, self.kappa_max)

    def step(self, dt: float, v: float, torque_l: float, torque_r: float, effort_l: float, effort_r: float) -> WalkerStep:
        p, s = self.params, self.state
        # front wheel angle dynamics (semi-implicit Euler)
        for side, tau in (("l", torque_l + effort_l), ("r", torque_r + effort_r)):
            a = getattr(s, f"alpha_{side}")
            r = getattr(s, f"rate_{side}")
            acc = (tau - p.friction * r) / p.inertia
            r = r + acc * dt
            a = a + r * dt
            if abs(a) > p.alpha_limit_rad:
                a = math.copysign(p.alpha_limit_rad, a)
                r = 0.0
            setattr(s, f"alpha_{side}", a)
            setattr(s, f"rate_{side}", r)
        ac = central_angle(s.alpha_l, s.alpha_r, p.wheelbase_m, p.track_m, self.kappa_max)
        omega = v * math.tan(ac) / p.wheelbase_m
        # exact integration of the unicycle over dt (arc)
        dth = omega * dt
        x0, y0, th0 = s.x, s.y, s.theta
        if abs(dth) > 1e-9:
            rad = v / omega
            x1 = x0 + rad * (math.sin(th0 + dth) - math.sin(th0))
            y1 = y0 - rad * (math.cos(th0 + dth) - math.cos(th0))
        else:
            x1 = x0 + v * dt * math.cos(th0 + dth / 2)
            y1 = y0 + v * dt * math.sin(th0 + dth / 2)
        collided = False
        if self.walls is not None:
            c0 = self.body_centre(x0, y0, th0)
            c1 = self.body_centre(x1, y1, th0 + dth)
            f = self.walls.free_fraction(c0[0], c0[1], c1[0], c1[1])
            if f < 1.0:  # stop at the last free point of this step
                collided = True
                f = max(0.0, f - 1e-3)
                x1, y1, dth = x0 + f * (x1 - x0), y0 + f * (y1 - y0), f * dth
                sign = 1.0 if v >= 0 else -1.0
                v, omega = 0.0, 0.0
        s.x, s.y = x1, y1
        s.theta = wrap(th0 + dth)
        s.v, s.omega = v, omega
        if collided:
            # rear wheels turned only over the free part of the step
            travel = sign * math.hypot(x1 - x0, y1 - y0)
            dl = travel - dth * p.rear_track_m / 2.0
            dr = travel + dth * p.rear_track_m / 2.0
            return self._encoders(dl, dr, collided=True)
        # passive rear wheels → encoders
        dl = (v - omega * p.rear_track_m / 2.0) * dt
        dr = (v + omega * p.rear_track_m / 2.0) * dt
        return self._encoders(dl, dr)

    def _encoders(self, dl: float, dr: float, collided: bool = False) -> WalkerStep:
        p = self.params
        out = []
        per_tick = 2 * math.pi * p.rear_wheel_radius_m / p.ticks_per_rev
        for i, d in enumerate((dl, dr)):
            if p.encoder_sigma > 0:
                d = d * (1.0 + self.rng.normal(0.0, p.encoder_sigma))
            self._tick_frac[i] += d / per_tick
            whole = math.floor(self._tick_frac[i])
            self._tick_frac[i] -= whole
            self._ticks[i] += int(whole)
            out.append(whole * per_tick)
        return WalkerStep(out[0], out[1], self._ticks[0], self._ticks[1], collided)
