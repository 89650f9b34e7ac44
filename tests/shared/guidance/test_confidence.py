"""ε: accepted classes (modes, the ambiguous band, turns that stay goal-directed) and the window's Confidence."""

from __future__ import annotations

import numpy as np
import pytest

from shared.bus.messages import Confidence
from shared.guidance.confidence import EpsilonRule, accepted_classes, epsilon, window_confidence
from shared.guidance.mission_geometry import Reference
from tests.factories import FakeModel


def ref(modes, kappa=0.0, cls="straight"):
    return Reference(0, 0, cls, 0.0, kappa, 0.0, "cell", tuple(modes))


def test_modes_whose_heading_matches_the_walkers_are_accepted() -> None:
    rule = EpsilonRule(accept_turning=False, ambiguous_band=False)
    r = ref([("straight", 0.0), ("left", 1.2)])
    assert accepted_classes(r, 0.0, rule) == ("straight",)
    assert accepted_classes(r, 1.0, rule) == ("left",)
    assert accepted_classes(r, 3.0, rule) == ()
    assert accepted_classes(r, 0.0, EpsilonRule(accept_modes=False, accept_turning=False, ambiguous_band=False)) == ("straight",)


def test_a_turn_is_accepted_while_the_heading_it_leads_to_stays_goal_directed() -> None:
    rule = EpsilonRule(ambiguous_band=False)  # accept_turning on: tolerance 0.6, turn threshold 0.12
    r = ref([("straight", 0.0)])
    assert accepted_classes(r, 0.0, rule) == ("left", "right", "straight")  # gentle curves across open floor
    assert accepted_classes(r, 0.55, rule) == ("right", "straight")  # turning left would leave every goal direction
    assert accepted_classes(r, -0.55, rule) == ("left", "straight")
    assert accepted_classes(r, 0.7, rule) == ("right",)  # only turning back towards the goal direction
    assert accepted_classes(r, 2.0, rule) == ()  # heading elsewhere: nothing is accepted


def test_the_ambiguous_band_of_the_reference_accepts_turn_and_straight() -> None:
    rule = EpsilonRule(accept_modes=False, accept_turning=False)
    assert accepted_classes(ref([], kappa=0.08, cls="left"), 0.0, rule) == ("left", "straight")  # Δθ* = 0.088
    assert accepted_classes(ref([], kappa=0.2, cls="left"), 0.0, rule) == ("left",)


def test_epsilon_sums_and_clips() -> None:
    c = Confidence(seq=0, p_left=0.2, p_right=0.3, p_straight=0.5, latent=[0.0] * 5)
    assert epsilon(c, ("left", "straight")) == pytest.approx(0.7) and epsilon(c, ()) == 0.0
    assert epsilon(c, ("left", "right", "straight")) == pytest.approx(1.0)


def test_window_confidence_normalises_and_keeps_the_fields() -> None:
    w = np.zeros((5, 12), np.float32)
    w[0] = np.linspace(0, 1.1, 12)
    w[2] = 1.0
    c = window_confidence(FakeModel(), w, robot_id="walker1", seq=3, x_m=1.0, y_m=2.0)
    assert c.p_left + c.p_right + c.p_straight == pytest.approx(1.0) and c.p_straight > 0.5
    assert (c.seq, c.x_m, c.y_m, len(c.latent)) == (3, 1.0, 2.0, 5)
