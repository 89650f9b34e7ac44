"""Confidence ε: how sure we are that the person moves the way people move here, towards this goal.

One home for it, used by the classifier service (the message), the controller's guidance
state machine and every offline tool (in-process demo, ``humanav assess``):

- :func:`window_confidence` — the :class:`~shared.bus.messages.Confidence` of one (5, n) window:
  the model's class probabilities, clipped and renormalised (p_straight takes the remainder so
  the three sum to 1), and its latent vector.
- :func:`accepted_classes` — the classes the classified window is compared with. The
  behavioural map assigns a window to the cell of its last sample, so (``epsilon_cell =
  window``, default) the reference is the one of the cell where the classified window ended (it
  trails the walker by about half the smoothing span); ``walker`` takes the walker's cell. With
  ``accept_modes`` (default) the classes are those of the cell's goal-directed behaviour modes
  (the mission's ``CellReference.accepted``) whose heading is within ``bmap.accept_tolerance_rad``
  of the walker's: straight on is accepted where people walk straight towards the goal, not where
  they walk straight somewhere else (``False``: the paper's single reference class c*). With
  ``accept_turning`` (default) a class is also accepted where the heading it leads to stays
  goal-directed: a window classified as a turn says the heading changes by at least the labels'
  ``windows.turn_threshold_rad`` over a window, so left (right) is accepted while the walker's
  heading plus (minus) that threshold is within the tolerance of a goal-directed mode of any class,
  and straight while the walker's heading is. People walk gentle curves across open floor where
  the synthetic population walks straight lines; a turn that keeps them on a way to the goal is
  not a deviation, a turn out of every goal-directed direction still is. With
  ``ambiguous_band`` a reference whose own turn over a window, Δθ* = κ*·(n−1)·δs, lies in the
  geometric labels' ambiguous band (between ``windows.straight_threshold_rad`` and
  ``windows.turn_threshold_rad``) accepts both the turn and straight: such a window is neither
  class by the labels' own definition.
- :func:`epsilon` — ε = Σ p(c) over the accepted classes, in [0, 1].
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from shared.bus.messages import Confidence
from shared.common.angles import wrap


class _Reference(Protocol):
    cls: str
    kappa: float
    modes: tuple[tuple[str, float], ...]

    def accepted_classes(self, heading: float, tol: float) -> set[str]: ...


@dataclass(frozen=True)
class EpsilonRule:
    """How ε is taken (the controller's and windows' settings that define it)."""

    epsilon_cell: str = "window"  # "window" | "walker"
    accept_modes: bool = True
    accept_turning: bool = True
    ambiguous_band: bool = True
    accept_tolerance_rad: float = 0.6
    window_n: int = 12
    window_ds_m: float = 0.1
    turn_threshold_rad: float = 0.12
    straight_threshold_rad: float = 0.06

    @classmethod
    def from_settings(cls, s: Any) -> EpsilonRule:
        c, w = s.controller, s.windows
        return cls(epsilon_cell=c.epsilon_cell, accept_modes=c.accept_modes, accept_turning=c.accept_turning,
                   ambiguous_band=c.ambiguous_band, accept_tolerance_rad=s.bmap.accept_tolerance_rad, window_n=w.n,
                   window_ds_m=w.ds_m, turn_threshold_rad=w.turn_threshold_rad,
                   straight_threshold_rad=w.straight_threshold_rad)  # fmt: skip


def window_confidence(model: Any, features: np.ndarray, **fields: Any) -> Confidence:
    """The Confidence of one (5, n) window; ``fields`` are the message's other fields (robot_id, seq, x_m, …)."""
    p, z = model.classify_one(np.asarray(features, dtype=np.float32))
    p = np.clip(np.asarray(p, dtype=np.float64), 0.0, 1.0)
    p = p / p.sum()
    return Confidence(p_left=float(p[0]), p_right=float(p[1]), p_straight=float(max(0.0, 1.0 - p[0] - p[1])),
                      latent=[float(v) for v in z], **fields)  # fmt: skip


def accepted_classes(ref: _Reference, heading: float, rule: EpsilonRule) -> tuple[str, ...]:
    """The reference class(es) of ``ref`` (the reference of the cell chosen by ``rule.epsilon_cell``)
    for a walker heading ``heading``; see the module docstring."""
    out = ref.accepted_classes(heading, rule.accept_tolerance_rad) if rule.accept_modes else {ref.cls}
    modes = getattr(ref, "modes", ())
    if rule.accept_modes and rule.accept_turning and modes:
        tol, thr = rule.accept_tolerance_rad, rule.turn_threshold_rad
        for k, sgn in (("left", 1.0), ("right", -1.0), ("straight", 0.0)):
            d = sgn * thr  # the heading this class leads to: a turn's worth of heading change
            if k not in out and any(abs(wrap(t - heading - d)) <= tol for _c, t in modes):
                out.add(k)
    if not rule.ambiguous_band:
        return tuple(sorted(out))
    dth = ref.kappa * (rule.window_n - 1) * rule.window_ds_m
    if abs(dth) < rule.turn_threshold_rad:
        out.add("straight")
    if dth > rule.straight_threshold_rad:
        out.add("left")
    if dth < -rule.straight_threshold_rad:
        out.add("right")
    return tuple(sorted(out))


def epsilon(conf: Confidence, classes: tuple[str, ...] | set[str]) -> float:
    """ε = Σ p(c) over ``classes``, clipped to [0, 1]."""
    return float(min(1.0, max(0.0, sum(conf.p(k) for k in classes))))
