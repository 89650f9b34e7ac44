"""Walker model: a FriWalk-like rollator (rear-axle unicycle, two steerable front wheels).

State: rear-axle midpoint (x, y), heading θ, front wheel angles α_l, α_r and rates.
Kinematics (paper eq. 1): ẋ = v cos θ, ẏ = v sin θ, θ̇ = ω with ω = v·tan(α_c)/L, where α_c
is the equivalent central (bicycle) steering angle of the two front wheels.
Front wheel dynamics per wheel: J·α̈ = τ_motor + τ_person − c·α̇, clamped to ±α_max.
The person sets the forward speed v. Rear wheels are passive: their encoders report the
travel of each rear wheel, v ∓ ω·T_r/2, quantised to encoder ticks with noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


def wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def ackermann_angles(omega: float, v: float, wheelbase: float, track: float) -> tuple[float, float]:
    """Front wheel angles (left, right) that realise yaw rate ω at speed v (Ackermann geometry).

    Curvature κ = ω/v; each wheel points perpendicular to the line from the instantaneous
    centre of rotation: tan α_l = L κ / (1 − κ T/2), tan α_r = L κ / (1 + κ T/2).
    """
    if abs(v) < 1e-6:
        return 0.0, 0.0
    k = omega / v
    al = math.atan2(wheelbase * k, 1.0 - k * track / 2.0)
    ar = math.atan2(wheelbase * k, 1.0 + k * track / 2.0)
    if v < 0:
        al, ar = -al, -ar
    return wrap(al), wrap(ar)


def central_angle(alpha_l: float, alpha_r: float, wheelbase: float, track: float) -> float:
    """Equivalent bicycle steering angle from the two front wheel angles (average curvature)."""
    kl = math.tan(alpha_l) / (wheelbase + math.tan(alpha_l) * track / 2.0) if abs(alpha_l) > 1e-9 else 0.0
    kr = math.tan(alpha_r) / (wheelbase - math.tan(alpha_r) * track / 2.0) if abs(alpha_r) > 1e-9 else 0.0
    k = 0.5 * (kl + kr)
    return math.atan(wheelbase * k)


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


@dataclass
class Walker:
    params: WalkerParams = field(default_factory=WalkerParams)
    state: WalkerState = field(default_factory=WalkerState)
    seed: int = 0

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng(self.seed)
        self._ticks = [0, 0]
        self._tick_frac = [0.0, 0.0]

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
        ac = central_angle(s.alpha_l, s.alpha_r, p.wheelbase_m, p.track_m)
        omega = v * math.tan(ac) / p.wheelbase_m
        # exact integration of the unicycle over dt (arc)
        dth = omega * dt
        if abs(dth) > 1e-9:
            rad = v / omega
            s.x += rad * (math.sin(s.theta + dth) - math.sin(s.theta))
            s.y += -rad * (math.cos(s.theta + dth) - math.cos(s.theta))
        else:
            s.x += v * dt * math.cos(s.theta + dth / 2)
            s.y += v * dt * math.sin(s.theta + dth / 2)
        s.theta += dth
        s.v, s.omega = v, omega
        # passive rear wheels → encoders
        dl = (v - omega * p.rear_track_m / 2.0) * dt
        dr = (v + omega * p.rear_track_m / 2.0) * dt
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
        return WalkerStep(out[0], out[1], self._ticks[0], self._ticks[1])
