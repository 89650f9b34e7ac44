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


def _wheel_curvature(alpha: float, lever: float, wheelbase: float, kappa_max: float) -> float:
    """The rear-axle curvature a front wheel at ``alpha`` implies (its ICR on the rear axle line); ``lever`` is
    the wheel's offset to the left (+T/2 left wheel, −T/2 right). An outer wheel turned past atan(2L/T) points at
    no ICR at all (the formula's sign flips): it counts as the tightest turn in its direction, ``kappa_max``."""
    t = math.tan(alpha)
    if abs(t) < 1e-12:
        return 0.0
    den = wheelbase + t * lever
    if den <= 1e-9:
        return math.copysign(kappa_max, t)
    return max(-kappa_max, min(kappa_max, t / den))


def max_curvature(alpha_limit: float, wheelbase: float, track: float) -> float:
    """The tightest Ackermann turn within the steering limit: the inner wheel at ``alpha_limit``."""
    t = math.tan(alpha_limit)
    return t / (wheelbase + t * track / 2.0)


def central_angle(alpha_l: float, alpha_r: float, wheelbase: float, track: float, kappa_max: float = math.inf) -> float:
    """Equivalent bicycle steering angle from the two front wheel angles (average curvature; each wheel's at most
    ``kappa_max``, see :func:`max_curvature`)."""
    kl = _wheel_curvature(alpha_l, track / 2.0, wheelbase, kappa_max)
    kr = _wheel_curvature(alpha_r, -track / 2.0, wheelbase, kappa_max)
    k = 0.5 * (kl + kr)
    return math.atan(wheelbase * k)
