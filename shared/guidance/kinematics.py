"""Walker kinematics the guidance needs: Ackermann front-wheel angles for a curvature, and the
equivalent central (bicycle) angle of two front-wheel angles (FriWalk-like rollator: rear-axle
unicycle, two steerable front wheels; wheelbase L rear axle → front axle, front track T)."""

from __future__ import annotations

import math

from shared.common.angles import wrap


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
