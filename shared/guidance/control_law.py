"""Control law: the paper's visco-elastic steering torque, modulated by the confidence.

For each front wheel w ∈ {left, right}:

    ω* = v·κ*                                   (reference curvature of the current cell)
    α*_w from ω*, v and the Ackermann geometry  (shared.guidance.kinematics.ackermann_angles)
    e_α = α*_w − α_w,    e_β = wrap((θ* + α*_w) − (θ + α_w))
    τ_α = a·e_α + b·ė_α, a = a0 + a1·λ, b = b0 + b1·λ
    τ_β = a_β·e_β + b_β·ė_β  (a_β = βa0 + βa1·λ, b_β = βb0 + βb1·λ)
    τ_w = λ·τ_α + (λ if modulate_beta else 1)·τ_β,     λ = 1 − ε(c*)

ε(c*) is the classifier's confidence that the person's last window belongs to the cell's
reference class c*. The paper writes τ = λ·τ_α + τ_β with unmodulated β gains but argues
that human-like motion should be left alone; whether τ_β is also scaled by λ is
ambiguous — ``controller.modulate_beta`` selects it (see README).

The baseline (Andreetto et al. 2019, the paper's comparison): a visco-elastic path
follower whose stiffness and damping grow with the deviation d from the planned path,
k = k0 + k1·d, c = d0 + d1·d, steering each wheel towards the direction that follows the path
and rejoins it — the path's heading at the walker's projection plus the wheel's Ackermann angle of
the path's curvature, plus atan(d_signed / look-ahead) towards the path (:func:`baseline_targets`) —
regardless of how human-like the motion is. A person exactly on the path feels no torque.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from shared.common.angles import wrap
from shared.guidance.kinematics import ackermann_angles


@dataclass(frozen=True)
class Gains:
    a0: float = 25.0
    a1: float = 15.0
    b0: float = 15.0
    b1: float = 10.0
    beta_a0: float = 25.0
    beta_a1: float = 0.0
    beta_b0: float = 25.0
    beta_b1: float = 0.0
    modulate_beta: bool = False
    turnaround_band_rad: float = 0.0

    @classmethod
    def from_settings(cls, c: object) -> Gains:
        return cls(**{f: getattr(c, f) for f in cls.__dataclass_fields__})


@dataclass
class WheelErrors:
    """Errors of one wheel and their rates."""

    e_alpha: float
    e_beta: float
    de_alpha: float
    de_beta: float


@dataclass(frozen=True)
class LawOutput:
    torque_left: float
    torque_right: float
    lam: float
    alpha_ref_left: float
    alpha_ref_right: float
    e_alpha_left: float
    e_alpha_right: float
    e_beta_left: float
    e_beta_right: float


TURNING_MIN_RAD = 0.05  # wheels turned less than this go straight: the shorter way round is taken


def turnaround_error(e: float, turning: float, band: float) -> float:
    """A heading error ``e`` (wrapped) within ``band`` of ±π: the walker comes round turning either way, so take the
    way its wheels already turn (``turning``, their mean angle; > 0 left) rather than fight the person's turn — and the
    torque does not flip from one stop to the other as the error crosses ±π. Otherwise ``e`` unchanged."""
    if band > 0.0 and abs(e) > math.pi - band and e * turning < 0.0 and abs(turning) > TURNING_MIN_RAD:
        return e - math.copysign(2.0 * math.pi, e)
    return e


def desired_wheel_angles(v: float, kappa_ref: float, wheelbase: float, track: float) -> tuple[float, float]:
    return ackermann_angles(v * kappa_ref, v if abs(v) > 1e-3 else 1e-3, wheelbase, track)


class ErrorDifferentiator:
    """Finite-difference rates of the four errors with a first-order low-pass (τ = ``tau`` s).

    ``update(..., rebase=True)`` takes the errors as the new baseline without differencing
    them: a step in the *reference* (the walker enters a cell with another θ*, κ*) must not
    reach the damping term as an infinite rate (derivative kick); the rates carry on.
    """

    def __init__(self, tau: float = 0.03) -> None:
        self.tau = tau
        self.prev: tuple[float, float, float, float] | None = None
        self.rates = (0.0, 0.0, 0.0, 0.0)
        self.t: float | None = None

    def reset(self) -> None:
        self.prev, self.t, self.rates = None, None, (0.0, 0.0, 0.0, 0.0)

    def update(
        self, t: float, errs: tuple[float, float, float, float], *, rebase: bool = False
    ) -> tuple[float, float, float, float]:
        if rebase or self.prev is None or self.t is None or t <= self.t:
            self.prev, self.t = errs, t
            return self.rates
        dt = t - self.t
        k = dt / (self.tau + dt)
        (e0, e1, e2, e3), (p0, p1, p2, p3), (r0, r1, r2, r3) = errs, self.prev, self.rates  # unrolled: every step
        self.rates = (r0 + k * (wrap(e0 - p0) / dt - r0), r1 + k * (wrap(e1 - p1) / dt - r1),
                      r2 + k * (wrap(e2 - p2) / dt - r2), r3 + k * (wrap(e3 - p3) / dt - r3))  # fmt: skip
        self.prev, self.t = errs, t
        return self.rates


def behavioural_torque(
    *,
    theta: float,
    v: float,
    alpha_left: float,
    alpha_right: float,
    theta_ref: float,
    kappa_ref: float,
    epsilon: float,
    gains: Gains,
    wheelbase: float,
    track: float,
    rates: tuple[float, float, float, float] | None = None,
    diff: ErrorDifferentiator | None = None,
    t: float = 0.0,
    limit: float = math.inf,
    reference_changed: bool = False,
) -> LawOutput:
    """The paper's law for both wheels. ``rates`` = (ė_α_l, ė_α_r, ė_β_l, ė_β_r), or, with ``diff``,
    the differentiator's rates after feeding it this step's errors at time ``t``
    (``reference_changed``: the reference stepped since the last call, so this step's errors
    rebase the differentiator instead of producing a derivative kick)."""
    eps = min(1.0, max(0.0, epsilon))
    lam = 1.0 - eps
    a_l_ref, a_r_ref = desired_wheel_angles(v, kappa_ref, wheelbase, track)
    ea_l = wrap(a_l_ref - alpha_left)
    ea_r = wrap(a_r_ref - alpha_right)
    turning = 0.5 * (alpha_left + alpha_right)
    eb_l = turnaround_error(wrap((theta_ref + a_l_ref) - (theta + alpha_left)), turning, gains.turnaround_band_rad)
    eb_r = turnaround_error(wrap((theta_ref + a_r_ref) - (theta + alpha_right)), turning, gains.turnaround_band_rad)
    d = (diff.update(t, (ea_l, ea_r, eb_l, eb_r), rebase=reference_changed) if diff is not None
         else rates or (0.0, 0.0, 0.0, 0.0))
    a = gains.a0 + gains.a1 * lam
    b = gains.b0 + gains.b1 * lam
    ab = gains.beta_a0 + gains.beta_a1 * lam
    bb = gains.beta_b0 + gains.beta_b1 * lam
    mb = lam if gains.modulate_beta else 1.0
    tl = lam * (a * ea_l + b * d[0]) + mb * (ab * eb_l + bb * d[2])
    tr = lam * (a * ea_r + b * d[1]) + mb * (ab * eb_r + bb * d[3])
    tl = max(-limit, min(limit, tl))
    tr = max(-limit, min(limit, tr))
    return LawOutput(tl, tr, lam, a_l_ref, a_r_ref, ea_l, ea_r, eb_l, eb_r)


@dataclass(frozen=True)
class BaselineGains:
    k0: float = 10.0
    k1: float = 40.0
    d0: float = 8.0
    d1: float = 20.0
    lookahead_m: float = 1.0
    turnaround_band_rad: float = 0.0


def baseline_targets(*, route_theta: float, route_kappa: float, signed_deviation: float, v: float, wheelbase: float,
                     track: float, lookahead: float) -> tuple[float, float]:
    """The absolute wheel directions (left, right) of the baseline: following the path (its heading and the Ackermann
    angles of its curvature) and turning back to it by atan(d / look-ahead) (``signed_deviation`` > 0: left of it)."""
    a_l, a_r = desired_wheel_angles(v, route_kappa, wheelbase, track)
    back = -math.atan2(signed_deviation, max(lookahead, 1e-6))
    return route_theta + a_l + back, route_theta + a_r + back


def baseline_torque(
    *,
    theta: float,
    alpha_left: float,
    alpha_right: float,
    heading_to_path: float | tuple[float, float],
    deviation: float,
    gains: BaselineGains,
    rates: tuple[float, float] | None = None,
    diff: ErrorDifferentiator | None = None,
    t: float = 0.0,
    limit: float = math.inf,
) -> tuple[float, float, float, float]:
    """Path-following baseline: wheels steered towards ``heading_to_path`` (absolute; one direction for both
    wheels or a (left, right) pair, :func:`baseline_targets`).

    Returns (τ_l, τ_r, e_l, e_r) with e = wrap(heading_to_path − (θ + α)); rates from ``rates``
    or, with ``diff``, from the differentiator fed this step's errors at time ``t``.
    """
    k = gains.k0 + gains.k1 * deviation
    c = gains.d0 + gains.d1 * deviation
    h_l, h_r = heading_to_path if isinstance(heading_to_path, tuple) else (heading_to_path, heading_to_path)
    turning = 0.5 * (alpha_left + alpha_right)
    e_l = turnaround_error(wrap(h_l - (theta + alpha_left)), turning, gains.turnaround_band_rad)
    e_r = turnaround_error(wrap(h_r - (theta + alpha_right)), turning, gains.turnaround_band_rad)
    d = diff.update(t, (e_l, e_r, 0.0, 0.0))[:2] if diff is not None else rates or (0.0, 0.0)
    tl = max(-limit, min(limit, k * e_l + c * d[0]))
    tr = max(-limit, min(limit, k * e_r + c * d[1]))
    return tl, tr, e_l, e_r
