"""The fast paths of the planning block give exactly the answers of the straightforward code they
replace (issue 19: the generated data set, and the behavioural-map ids built from it, must not change).

* ``FreeSpaceChecker.segments_clear``: the dense filtered-predicate test vs GEOS (random, touching,
  collinear and zero-length segments);
* ``G2Spline.fit``: the Newton iteration on Python floats vs the array version it replaced (kept here
  as the reference);
* fixed-step sampling (:func:`sample_splines`, sample to sample per span) vs the general sort.
"""

from __future__ import annotations

import numpy as np
import pytest
from pyclothoids._clothoids_cpp import ClothoidCurve

from shared.common.angles import wrap_array
from shared.maps.loading import load_map
from shared.planning.clothoid_spline import (
    _FD,
    _G1_TOL,
    G2Spline,
    SplineError,
    _continuous_headings,
    _thomas_list,
    _unwrap,
    sample_splines,
)
from shared.planning.free_space import free_space_checker


@pytest.mark.parametrize("name", ["cross", "povo2Atrium"])
def test_dense_segment_test_equals_geos(name: str) -> None:
    rng = np.random.default_rng(3)
    chk = free_space_checker(load_map(name), 0.2)
    assert chk._dense is not None
    x0, y0, x1, y1 = chk.geom.bounds
    p0 = rng.uniform((x0 - 1, y0 - 1), (x1 + 1, y1 + 1), (3000, 2))
    S = chk.segments
    k = rng.integers(0, len(S), 500)
    on = S[k, 0] + rng.uniform(0, 1, (500, 1)) * (S[k, 1] - S[k, 0])  # points on the boundary
    q0 = np.concatenate([p0, on, S[k, 0], on])
    q1 = np.concatenate([p0 + rng.normal(0, 2, p0.shape), on + rng.normal(0, 1, on.shape),
                         S[k, 0] + 2 * (S[k, 1] - S[k, 0]), on])  # crossing/touching, collinear overlap, zero length
    fast = chk.segments_clear(q0, q1)
    assert np.array_equal(fast, chk._geos_clear(q0, q1))
    assert 0 < fast.sum() < len(fast)


def _reference_fit(P: np.ndarray, theta0: float | None, theta1: float | None, max_iter: int = 40,
                   tol: float = 1e-10) -> tuple[np.ndarray, ...]:
    """The array version of G2Spline.fit's Newton iteration (before issue 19): theta, k0, dk, L, iterations."""
    c = ClothoidCurve()
    PL = P.tolist()

    def spans(t0: list[float], t1: list[float]) -> tuple[np.ndarray, ...]:
        out = []
        for j in range(len(PL) - 1):
            c.build_G1(PL[j][0], PL[j][1], t0[j], PL[j + 1][0], PL[j + 1][1], t1[j], _G1_TOL)
            out.append((c.KappaStart(), c.KappaEnd(), c.dk(), c.length()))
        return tuple(np.array(v) for v in zip(*out, strict=True))

    d = np.diff(P, axis=0)
    chord = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    n = len(P)
    th = np.empty(n)
    th[0], th[-1] = chord[0], chord[-1]
    th[1:-1] = 0.5 * (chord[:-1] + chord[1:])
    free = np.ones(n, dtype=bool)
    if theta0 is not None:
        th[0], free[0] = chord[0] + wrap_array(theta0 - chord[0]), False
    if theta1 is not None:
        th[-1], free[-1] = chord[-1] + wrap_array(theta1 - chord[-1]), False
    fi = np.flatnonzero(free)

    def residual(th: np.ndarray) -> tuple[np.ndarray, ...]:
        ks, ke, dk, L = spans(th[:-1].tolist(), th[1:].tolist())
        r = np.concatenate([[ks[0]], ke[:-1] - ks[1:], [ke[-1]]])
        return r[fi], ks, ke, dk, L

    def jac(th: np.ndarray, ks: np.ndarray, ke: np.ndarray) -> tuple[list[float], ...]:
        tp = th + _FD
        ks_a, ke_a = spans(tp[:-1].tolist(), th[1:].tolist())[:2]
        ks_b, ke_b = spans(th[:-1].tolist(), tp[1:].tolist())[:2]
        dks0, dke0, dks1, dke1 = (ks_a - ks) / _FD, (ke_a - ke) / _FD, (ks_b - ks) / _FD, (ke_b - ke) / _FD
        lower, diag, upper = np.zeros(n), np.empty(n), np.zeros(n)
        diag[0], upper[0], diag[-1], lower[-1] = dks0[0], dks1[0], dke1[-1], dke0[-1]
        lower[1:-1], diag[1:-1], upper[1:-1] = dke0[:-1], dke1[:-1] - dks0[1:], -dks1[1:]
        lo, hi = fi[0], fi[-1] + 1
        return lower[lo:hi].tolist(), diag[lo:hi].tolist(), upper[lo:hi].tolist()

    it, (r, ks, ke, dk, L) = 0, residual(th)
    norm = np.max(np.abs(r)) if len(r) else 0.0
    J, last = None, 1.0
    while norm > tol:
        if it >= max_iter:
            raise SplineError("no convergence")
        it += 1
        if J is None or last > 0.05:
            J = jac(th, ks, ke)
        step = np.array(_thomas_list(*J, (-r).tolist()))
        if not np.all(np.isfinite(step)):
            raise SplineError("singular")
        step, lam = np.clip(step, -0.5, 0.5), 1.0
        for _ in range(12):
            th_new = th.copy()
            th_new[fi] += lam * step
            r_new, ks_new, ke_new, dk_new, L_new = residual(th_new)
            norm_new = np.max(np.abs(r_new))
            if norm_new < norm or norm_new <= tol:
                break
            lam *= 0.5
            J = jac(th, ks, ke)
            step = np.clip(np.array(_thomas_list(*J, (-r).tolist())), -0.5, 0.5)
        else:
            raise SplineError("line search failed")
        last = norm_new / norm if norm > 0 else 0.0
        th, r, ks, ke, dk, L, norm = th_new, r_new, ks_new, ke_new, dk_new, L_new, norm_new
    return _continuous_headings(th, ks, dk, L), ks, dk, L, np.array(it)


def test_spline_fit_equals_the_array_version_bit_for_bit() -> None:
    rng = np.random.default_rng(11)
    compared = 0
    for i in range(40):
        P = np.cumsum(rng.normal(0, 2, (int(rng.integers(2, 7)), 2)), axis=0)
        t0 = None if i % 3 == 0 else float(rng.uniform(-3, 3))
        t1 = None if i % 2 == 0 else float(rng.uniform(-3, 3))
        try:
            ref = _reference_fit(P, t0, t1)
        except SplineError:
            with pytest.raises(SplineError):
                G2Spline.fit(P, t0, t1)
            continue
        sp = G2Spline.fit(P, t0, t1)
        for a, b in zip((sp.theta, sp.k0, sp.dk, sp.L, np.array(sp.iterations)), ref, strict=True):
            assert np.array_equal(a, b)
        compared += 1
    assert compared >= 30


def test_fixed_step_sampling_equals_the_general_evaluation() -> None:
    rng = np.random.default_rng(5)
    for i in range(30):
        sp = G2Spline.fit(np.cumsum(rng.normal(0, 2, (int(rng.integers(2, 7)), 2)), axis=0),
                          None if i % 2 else float(rng.uniform(-3, 3)))
        for ds in (0.1, 0.037):
            s = np.arange(int(np.floor(sp.length / ds + 1e-9)) + 1) * ds
            path, span = sample_splines([sp], ds)[0]
            for a, b in zip((path.x, path.y, path.theta, path.kappa, span), sp._eval(s), strict=True):
                assert np.array_equal(a, b)
            assert np.array_equal(path.s, s)


def test_unwrap_shortcut_equals_numpy() -> None:
    rng = np.random.default_rng(2)
    for i in range(500):
        a = rng.uniform(-4, 4, int(rng.integers(1, 8)))
        if i % 5 == 0:
            a[0] = -0.0
        if i % 7 == 0 and len(a) > 1:
            a[1] = a[0] + np.pi  # a step of exactly π
        u, v = _unwrap(a), np.unwrap(a)
        assert np.array_equal(u, v) and np.array_equal(np.signbit(u), np.signbit(v))


def test_continuous_headings_equal_the_numpy_scalar_loop() -> None:
    rng = np.random.default_rng(4)
    for i in range(300):
        m = int(rng.integers(1, 6))
        th, k0, dk, L = rng.uniform(-7, 7, m + 1), rng.normal(0, 1, m), rng.normal(0, 0.5, m), rng.uniform(0.1, 8, m)
        th[0] = -0.0 if i % 4 == 0 else th[0]
        ref = th.copy()
        for j in range(m):
            end = ref[j] + k0[j] * L[j] + 0.5 * dk[j] * L[j] * L[j]
            ref[j + 1] += 2.0 * np.pi * round((end - ref[j + 1]) / (2.0 * np.pi))
        out = _continuous_headings(th, k0, dk, L)
        assert np.array_equal(out, ref) and np.array_equal(np.signbit(out), np.signbit(ref))
