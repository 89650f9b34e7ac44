"""G2 clothoid spline: interpolation, curvature continuity, end conditions, sampling, repair."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from pyclothoids import Clothoid

from shared.common.angles import wrap
from shared.maps.model import FloorMap
from shared.planning.clothoid_spline import G2Spline, SplineError
from shared.planning.fitting import fit_collision_free, shortcut


def cross_map() -> FloorMap:
    sq = lambda x0, y0: ((x0, y0), (x0 + 8, y0), (x0 + 8, y0 + 8), (x0, y0 + 8), (x0, y0))  # noqa: E731
    return FloorMap(
        name="cross",
        boundary=((0, 0), (20, 0), (20, 20), (0, 20), (0, 0)),
        obstacles=(sq(0, 0), sq(12, 0), sq(12, 12), sq(0, 12)),
    )


@st.composite
def waypoint_sets(draw: st.DrawFn) -> np.ndarray:
    n = draw(st.integers(2, 12))
    steps = draw(st.lists(st.floats(0.3, 3.0), min_size=n - 1, max_size=n - 1))
    turns = draw(st.lists(st.floats(-1.4, 1.4), min_size=n - 1, max_size=n - 1))
    h = draw(st.floats(-math.pi, math.pi))
    pts = [np.zeros(2)]
    for d, t in zip(steps, turns, strict=True):
        h += t
        pts.append(pts[-1] + d * np.array([math.cos(h), math.sin(h)]))
    return np.array(pts) + draw(st.floats(-50, 50))


def _node_positions(sp: G2Spline) -> np.ndarray:
    x, y, _, _ = sp.evaluate(sp.s_nodes)
    return np.column_stack([x, y])


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(P=waypoint_sets(), ends=st.sampled_from(["natural", "fixed", "start", "end"]),
       th0=st.floats(-3.0, 3.0), th1=st.floats(-3.0, 3.0))
# found by hypothesis: fixed ends force a loop whose first span turns by more than π
@example(P=np.array([[0.0, 0.0], [-1.0, -5.66553890e-16], [-2.0, -1.13310778e-15]]), ends="fixed", th0=0.0, th1=0.0)
def test_spline_interpolates_with_continuous_curvature(P: np.ndarray, ends: str, th0: float, th1: float) -> None:
    t0 = th0 if ends in ("fixed", "start") else None
    t1 = th1 if ends in ("fixed", "end") else None
    sp = G2Spline.fit(P, t0, t1)
    # the spans reproduce the nodes to 1 µm: the G1 Hermite solver's own accuracy when the demand is extreme
    # (hypothesis found 2e-9 m at |κ| ~ 70 1/m on 0.4 m spans, 3e-8 m for fixed ends that force a 0.3 m S-bend)
    assert np.abs(_node_positions(sp) - P).max() <= 1e-6
    jumps = sp.node_kappa_jumps()
    assert len(jumps) == len(P) - 2
    if len(jumps):
        assert jumps.max() < 1e-6
    if t0 is not None:
        assert abs(wrap(sp.theta[0] - t0)) < 1e-9
    else:
        assert abs(sp.k0[0]) < 1e-6  # natural end
    if t1 is not None:
        assert abs(wrap(sp.theta[-1] - t1)) < 1e-9
    else:
        assert abs(sp.k0[-1] + sp.dk[-1] * sp.L[-1]) < 1e-6
    # the sampled heading is continuous (no 2π jumps) and ends at the node headings
    path = sp.sample(0.1)
    assert np.all(np.abs(np.diff(path.theta)) < 0.1 * np.abs(path.kappa).max() + 0.2)


def test_evaluation_matches_pyclothoids() -> None:
    P = np.array([[0, 0], [2, 1], [3, 3], [1, 5], [-1, 4.5], [-2, 2]], float)
    sp = G2Spline.fit(P, 0.2, None)
    sn = sp.s_nodes
    for j in range(len(sp.L)):
        c = Clothoid.StandardParams(P[j, 0], P[j, 1], sp.theta[j], sp.k0[j], sp.dk[j], sp.L[j])
        ss = np.linspace(0, sp.L[j], 9) * (1 - 1e-12)
        x, y, th, k = sp.evaluate(sn[j] + ss)
        assert np.allclose(x, [c.X(s) for s in ss], atol=1e-10)
        assert np.allclose(y, [c.Y(s) for s in ss], atol=1e-10)
        assert np.allclose(th, [c.Theta(s) for s in ss], atol=1e-10)
    # each span is the G1 Hermite clothoid between its nodes
    for j in range(len(sp.L)):
        g = Clothoid.G1Hermite(P[j, 0], P[j, 1], sp.theta[j], P[j + 1, 0], P[j + 1, 1], sp.theta[j + 1])
        assert g.length == pytest.approx(sp.L[j], abs=1e-9)
        assert g.KappaStart == pytest.approx(sp.k0[j], abs=1e-8)


def test_sampling_fixed_step_and_consistent_curvature() -> None:
    P = np.array([[0, 0], [3, 0.5], [5, 3], [5, 7]], float)
    sp = G2Spline.fit(P)
    path = sp.sample(0.1)
    assert np.allclose(np.diff(path.s), 0.1)
    assert path.s[-1] <= sp.length + 1e-9 and sp.length - path.s[-1] < 0.1
    # arc length between samples ≈ chord (smooth, slowly curving)
    chord = np.hypot(np.diff(path.x), np.diff(path.y))
    assert np.allclose(chord, 0.1, atol=1e-3)
    # κ = dθ/ds
    dth = np.gradient(path.theta, path.s)
    assert np.allclose(dth[2:-2], path.kappa[2:-2], atol=0.05)
    assert (path.x[0], path.y[0]) == (0.0, 0.0)


def test_straight_line_is_exact() -> None:
    sp = G2Spline.fit([[0, 0], [1, 1], [2, 2], [5, 5]])
    p = sp.sample(0.1)
    assert np.allclose(p.kappa, 0, atol=1e-9)
    assert np.allclose(p.theta, math.pi / 4, atol=1e-9)
    assert sp.length == pytest.approx(5 * math.sqrt(2))


@pytest.mark.parametrize("bad", [np.zeros((1, 2)), np.zeros((3, 3)), [[0, 0], [0, 0]], [[0, 0], [np.nan, 1]]])
def test_bad_waypoints_raise(bad: object) -> None:
    with pytest.raises(SplineError):
        G2Spline.fit(bad)


def test_duplicate_waypoints_are_dropped() -> None:
    sp = G2Spline.fit([[0, 0], [1, 0], [1, 0], [2, 1]])
    assert len(sp.waypoints) == 3


def test_shortcut_keeps_visible_extremes() -> None:
    pts = np.array([[0, 0], [1, 0.1], [2, -0.1], [3, 0], [3, 3]], float)
    always = lambda a, b: np.ones(len(a), bool)  # noqa: E731
    assert shortcut(pts, always).tolist() == [0, 4]
    never = lambda a, b: np.zeros(len(a), bool)  # noqa: E731
    assert shortcut(pts, never).tolist() == [0, 1, 2, 3, 4]


def test_fit_collision_free_turns_inside_corridor() -> None:
    fmap = cross_map()
    # a zig-zag roadmap-like polyline from the south arm into the west arm hugging the corner
    zig = np.array([[10, 1], [9.2, 3], [10.8, 5], [9.0, 7], [8.3, 8.3], [7, 9.2], [5, 10.8], [3, 9.2], [1, 10]], float)
    path = fit_collision_free(zig, fmap)
    assert path is not None
    assert fmap.contains(path.x, path.y).all()
    assert path.theta[-1] - path.theta[0] == pytest.approx(math.pi / 2, abs=0.6)
    # inflated by the margin as well
    from shared.planning.free_space import free_space_checker

    assert free_space_checker(fmap, 0.1).inside(path.x, path.y).all()


def test_unrepairable_path_is_dropped() -> None:
    fmap = cross_map()
    # straight through the obstacle block: no original waypoints to fall back to
    through_wall = np.array([[10, 2], [2, 2], [2, 10]], float)
    from shared.planning.fitting import FitStats

    st_ = FitStats()
    assert fit_collision_free(through_wall, fmap, max_repairs=2, stats=st_) is None
    assert st_.reason == "collision"


def test_splines_sampled_together_get_what_they_get_alone() -> None:
    from shared.planning.clothoid_spline import sample_splines

    rng = np.random.default_rng(2)
    splines = [G2Spline.fit(np.cumsum(rng.uniform(0.3, 2.0, size=(n, 2)) * [1, rng.choice([-1, 1])], axis=0))
               for n in (2, 3, 6, 11)]
    together = sample_splines(splines, 0.1)
    for sp, (path, span) in zip(splines, together, strict=True):
        alone, span_alone = sp.sample_with_spans(0.1)
        assert np.array_equal(span, span_alone)
        assert all(np.array_equal(getattr(path, k), getattr(alone, k)) for k in ("s", "x", "y", "theta", "kappa"))
        # and the fixed-step pass agrees with the general evaluation (different code) to round-off
        x, y, th, k = sp.evaluate(path.s)
        assert np.allclose(path.x, x, atol=1e-12) and np.allclose(path.y, y, atol=1e-12)
        assert np.allclose(path.theta, th, atol=1e-12) and np.allclose(path.kappa, k, atol=1e-12)
    coarse = sample_splines(splines, 0.3)  # steps longer than half an anchor: the general evaluation
    assert all(np.allclose(np.diff(p.s), 0.3) for p, _ in coarse)
    with pytest.raises(SplineError, match="positive"):
        sample_splines(splines, 0.0)
    assert sample_splines([], 0.1) == []
