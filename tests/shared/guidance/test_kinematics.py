"""Ackermann wheel angles and the central (bicycle) angle of two wheel angles."""

from __future__ import annotations

import math

import pytest

from shared.guidance.kinematics import ackermann_angles, central_angle, max_curvature

L, T = 0.6, 0.5


@pytest.mark.parametrize("kappa", [-2.0, -0.5, 0.0, 0.3, 1.5])
def test_central_angle_inverts_ackermann(kappa: float) -> None:
    al, ar = ackermann_angles(kappa * 0.5, 0.5, L, T)
    assert central_angle(al, ar, L, T) == pytest.approx(math.atan(L * kappa), abs=1e-9)


def test_an_outer_wheel_past_its_geometric_limit_is_the_tightest_turn_not_a_flipped_one() -> None:
    """Both wheels at the 1.2 rad stop turning right: the outer (left) wheel is past atan(2L/T) ≈ 1.176 rad, where
    the ICR formula's sign flips (a curvature of +60 1/m, spinning the walker the wrong way round). With the cap it
    counts as the tightest turn the steering allows, to the right."""
    k_max = max_curvature(1.2, L, T)
    assert k_max == pytest.approx(math.tan(1.2) / (L + math.tan(1.2) * T / 2))
    t = math.tan(-1.2)
    assert t / (L + t * T / 2) > 50  # the bare ICR formula for the left wheel: a tight *left* turn
    capped = central_angle(-1.2, -1.2, L, T, k_max)
    assert capped == pytest.approx(-math.atan(L * k_max), abs=1e-9)  # both wheels' curvatures at −k_max
    # near the limit (outer wheel at 1.09 rad: radius 6 cm uncapped) the cap holds it to the tightest turn too
    assert abs(math.tan(central_angle(-1.09, -1.09, L, T, k_max)) / L) <= k_max + 1e-9
    # within Ackermann the cap changes nothing
    al, ar = ackermann_angles(1.0 * 0.5, 0.5, L, T)
    assert central_angle(al, ar, L, T, k_max) == central_angle(al, ar, L, T)
