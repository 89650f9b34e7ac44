"""Control law: the paper's visco-elastic torque modulated by λ = 1 − ε, the error
differentiator (no derivative kick on a reference step) and the path-following baseline."""

import math

import pytest

from shared.guidance.control_law import BaselineGains, ErrorDifferentiator, Gains, baseline_torque, behavioural_torque

L, T = 0.6, 0.5
PAPER = Gains(modulate_beta=True)
LITERAL = Gains(modulate_beta=False)


def law(**kw):
    args = dict(theta=0.0, v=0.6, alpha_left=0.0, alpha_right=0.0, theta_ref=0.0, kappa_ref=0.0, epsilon=0.0,
                gains=PAPER, wheelbase=L, track=T)  # fmt: skip
    args.update(kw)
    return behavioural_torque(**args)


def test_on_reference_no_torque_and_lambda_is_one_minus_epsilon():
    for eps in (0.0, 0.3, 1.0):
        out = law(epsilon=eps)
        assert out.torque_left == 0.0 and out.torque_right == 0.0
        assert out.lam == pytest.approx(1.0 - eps)
    assert law(epsilon=1.7).lam == 0.0 and law(epsilon=-2.0).lam == 1.0  # ε is clamped to [0, 1]


def test_heading_right_of_reference_turns_left_and_confidence_softens_it():
    unsure = law(theta=-0.4, epsilon=0.0)
    sure = law(theta=-0.4, epsilon=0.9)
    assert unsure.e_beta_left == pytest.approx(0.4) and unsure.torque_left > 0 and unsure.torque_right > 0
    assert unsure.torque_left == pytest.approx(PAPER.beta_a0 * 0.4)  # λ = 1: the stiffness on e_β
    assert 0 < sure.torque_left == pytest.approx(0.1 * unsure.torque_left)
    assert law(theta=+0.4).torque_left < 0  # mirror image


def test_modulate_beta_off_keeps_the_heading_spring_at_full_confidence():
    assert law(theta=-0.4, epsilon=1.0).torque_left == 0.0
    lit = law(theta=-0.4, epsilon=1.0, gains=LITERAL)
    assert lit.torque_left == pytest.approx(LITERAL.beta_a0 * 0.4)


def test_reference_curvature_sets_ackermann_wheel_angles():
    out = law(kappa_ref=1.0)  # a left turn of radius 1 m: the inner (left) wheel steers more
    assert out.alpha_ref_left > out.alpha_ref_right > 0
    assert out.alpha_ref_left == pytest.approx(math.atan(L / (1.0 - T / 2)))
    assert out.torque_left > out.torque_right > 0


def test_torque_limit_saturates():
    out = law(theta=-3.0, limit=8.0)
    assert out.torque_left == 8.0 and out.torque_right == 8.0


def test_differentiator_rates_and_no_kick_on_a_reference_step():
    d = ErrorDifferentiator(tau=0.0)
    d.update(0.0, (0.0, 0.0, 0.0, 0.0))
    assert d.update(0.01, (0.01, 0.0, -0.02, 0.0)) == pytest.approx((1.0, 0.0, -2.0, 0.0))
    # a reference step of 0.5 rad: differenced it would be a 50 rad/s rate; rebased it is none
    assert d.update(0.02, (0.51, 0.0, -0.02, 0.0), rebase=True) == pytest.approx((1.0, 0.0, -2.0, 0.0))
    assert d.update(0.03, (0.52, 0.0, -0.02, 0.0)) == pytest.approx((1.0, 0.0, 0.0, 0.0))
    kick = ErrorDifferentiator(tau=0.0)
    kick.update(0.0, (0.0,) * 4)
    assert kick.update(0.01, (0.5, 0.0, 0.0, 0.0))[0] == pytest.approx(50.0)


def test_law_with_reference_changed_has_only_the_spring_after_a_step():
    d = ErrorDifferentiator(tau=0.0)
    law(theta=0.0, diff=d, t=0.0)
    stepped = law(theta=0.0, theta_ref=0.3, diff=d, t=0.01, reference_changed=True)
    assert stepped.torque_left == pytest.approx(PAPER.beta_a0 * 0.3)
    d2 = ErrorDifferentiator(tau=0.0)
    law(theta=0.0, diff=d2, t=0.0)
    kicked = law(theta=0.0, theta_ref=0.3, diff=d2, t=0.01)
    assert kicked.torque_left > 10 * stepped.torque_left


def test_baseline_stiffness_grows_with_deviation():
    g = BaselineGains()
    near = baseline_torque(theta=0.0, alpha_left=0.0, alpha_right=0.0, heading_to_path=0.2, deviation=0.0, gains=g)
    far = baseline_torque(theta=0.0, alpha_left=0.0, alpha_right=0.0, heading_to_path=0.2, deviation=1.0, gains=g)
    assert near[0] == pytest.approx(g.k0 * 0.2) and far[0] == pytest.approx((g.k0 + g.k1) * 0.2)
    assert near[2] == pytest.approx(0.2)


def test_turnaround_takes_the_way_the_wheels_already_turn():
    band = Gains(modulate_beta=True, turnaround_band_rad=0.785)
    # reference 150° to the left of the heading; the person has turned the wheels right (the long way round)
    behind = dict(theta=0.0, theta_ref=math.radians(150), alpha_left=-0.3, alpha_right=-0.3)
    assert law(**behind).torque_left > 0  # the shorter way round: against the person's turn
    out = law(**behind, gains=band)
    assert out.torque_left < 0 and out.torque_right < 0  # the person's way round: with their turn
    assert out.e_beta_left == pytest.approx(math.radians(150) + 0.3 - 2 * math.pi)
    # wheels straight, or turned the shorter way, or the reference outside the band: the shorter way, as before
    for kw in (dict(alpha_left=0.0, alpha_right=0.0), dict(alpha_left=0.3, alpha_right=0.3),
               dict(theta_ref=math.radians(100))):
        assert law(**{**behind, **kw}, gains=band).torque_left > 0, kw
    # the torque no longer flips from one stop to the other as the error crosses ±π under a right turn
    sweep = [math.radians(a) for a in range(150, 211, 5)]
    turn = dict(theta=0.0, alpha_left=-0.3, alpha_right=-0.3)
    assert {math.copysign(1, law(**turn, theta_ref=a).torque_left) for a in sweep} == {1.0, -1.0}
    assert all(law(**turn, theta_ref=a, gains=band).torque_left < 0 for a in sweep)


def test_baseline_turnaround_takes_the_way_the_wheels_already_turn():
    args = dict(theta=0.0, alpha_left=-0.3, alpha_right=-0.3, heading_to_path=math.radians(150), deviation=0.0)
    assert baseline_torque(**args, gains=BaselineGains())[0] > 0
    assert baseline_torque(**args, gains=BaselineGains(turnaround_band_rad=0.785))[0] < 0
