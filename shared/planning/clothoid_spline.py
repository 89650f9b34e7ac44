"""G2 clothoid splines through waypoints (Bertolazzi & Frego formulation).

A spline through waypoints P0..P(N-1) is one clothoid per span, each the solution of the
G1 Hermite problem between consecutive waypoints for given node headings θ_i
(``pyclothoids`` / Clothoids C++ ``build_G1``). The headings are solved by Newton's method
so that curvature is continuous at every interior node:

    r_i = κ_end(span i-1) − κ_start(span i) = 0,   i = 1..N-2

The Jacobian is tridiagonal (span i depends only on θ_i, θ_{i+1}); its entries come from
one-sided finite differences of the G1 solution (two extra G1 solves per span) and the
system is solved by the Thomas algorithm; the iteration runs on Python floats (the systems have a
few unknowns; numpy's per-call cost would dominate, and the IEEE operations are the same). End conditions: a fixed end
heading, or a natural end (κ = 0 there). Newton starts from chord bisectors and is damped
(step halving) when the residual does not decrease.

Sampling at a fixed arc-length step is vectorised: positions are integrated with 8-point
Gauss–Legendre quadrature from anchors every ``_ANCHOR`` metres along each span (exact to
~1e-13 m), headings and curvatures are closed form (θ = θ0 + κ0 t + ½ κ′ t²).

A roadmap polyline becomes a collision-free sampled path in :mod:`shared.planning.fitting`.
The paper's optional ∫κ′² refinement is not implemented (headings are fixed by G2
continuity through the kept waypoints; smoothness comes from shortcutting instead).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from pyclothoids._clothoids_cpp import ClothoidCurve

from shared.common.angles import wrap_array
from shared.planning.sampling import SampledPath

_GL_X, _GL_W = np.polynomial.legendre.leggauss(6)
_ANCHOR = 0.2  # longest interval integrated by one quadrature (m)
_FD = 1e-7  # finite-difference step for the Jacobian (rad)
_TOL = 1e-10  # curvature continuity tolerance (1/m)
_G1_TOL = 1e-12


def _gl_sum(f: np.ndarray) -> np.ndarray:
    """``f @ _GL_W`` for f (N, q), summed node by node in a fixed order: elementwise, so a row's value does not
    depend on the other rows (a BLAS product's summation order depends on the array's size and alignment)."""
    acc = f[:, 0] * _GL_W[0]
    for q in range(1, len(_GL_W)):
        acc = acc + f[:, q] * _GL_W[q]
    return acc


def _quad(theta: np.ndarray, k0: np.ndarray, dk: np.ndarray, j: np.ndarray, ta: np.ndarray,
          tb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """∫ cos θ, ∫ sin θ over [ta, tb] of span j (Gauss–Legendre; node headings θ, κ0, κ′ per span)."""
    half = 0.5 * (tb - ta)
    mid = 0.5 * (tb + ta)
    tq = mid[:, None] + half[:, None] * _GL_X[None, :]
    th = theta[j][:, None] + (k0[j][:, None] + 0.5 * dk[j][:, None] * tq) * tq
    return half * _gl_sum(np.cos(th)), half * _gl_sum(np.sin(th))


class SplineError(ValueError):
    """The waypoints cannot be fitted (too few, non-finite, or Newton did not converge)."""


def _unwrap(a: np.ndarray) -> np.ndarray:
    """``np.unwrap(a)``; without its machinery when no step reaches π (its corrections are then +0.0)."""
    if len(a) < 2 or bool((np.abs(np.diff(a)) < np.pi).all()):
        up = a.copy()
        up[1:] += 0.0
        return up
    return np.unwrap(a)


def _spans_list(
    c: ClothoidCurve, P: list[list[float]], th0: list[float], th1: list[float], full: bool = False
) -> tuple[list[float], ...]:
    """κ_start, κ_end (and, with ``full``, κ′ and length) of every span's G1 clothoid, as lists."""
    build, kS, kE = c.build_G1, c.KappaStart, c.KappaEnd
    ks: list[float] = []
    ke: list[float] = []
    if not full:
        for j in range(len(P) - 1):
            a, b = P[j], P[j + 1]
            build(a[0], a[1], th0[j], b[0], b[1], th1[j], _G1_TOL)
            ks.append(kS())
            ke.append(kE())
        return ks, ke
    dk: list[float] = []
    L: list[float] = []
    dkf, length = c.dk, c.length
    for j in range(len(P) - 1):
        a, b = P[j], P[j + 1]
        build(a[0], a[1], th0[j], b[0], b[1], th1[j], _G1_TOL)
        ks.append(kS())
        ke.append(kE())
        dk.append(dkf())
        L.append(length())
    return ks, ke, dk, L


def _max_abs(v: list[float]) -> float:
    """``np.max(np.abs(v))`` of a non-empty list (NaN if any element is NaN, as numpy)."""
    m = max(abs(x) for x in v)
    return m if all(x == x for x in v) else math.nan


def _thomas_list(a: list[float], b: list[float], c: list[float], d: list[float]) -> list[float]:
    """Solve a tridiagonal system (a: sub-diagonal with a[0] unused, b: diagonal, c: super); NaN if singular."""
    n = len(b)
    cp = [0.0] * n
    dp = [0.0] * n
    beta = b[0]
    if beta == 0.0:
        return [math.nan] * n
    cp[0] = c[0] / beta
    dp[0] = d[0] / beta
    for i in range(1, n):
        beta = b[i] - a[i] * cp[i - 1]
        if beta == 0.0:
            return [math.nan] * n
        cp[i] = c[i] / beta
        dp[i] = (d[i] - a[i] * dp[i - 1]) / beta
    x = [0.0] * n
    x[-1] = dp[-1]
    for i in range(n - 2, -1, -1):
        x[i] = dp[i] - cp[i] * x[i + 1]
    return x


def _continuous_headings(th: np.ndarray, k0: np.ndarray, dk: np.ndarray, L: np.ndarray) -> np.ndarray:
    """Node headings on the branch each span really turns to: a span may turn by more than π
    (a loop forced by fixed end headings), so node i+1 gets the multiple of 2π that puts it at
    span i's own end heading θ_i + κ0·L + κ′·L²/2 (values unchanged modulo 2π)."""
    out = np.asarray(th, float).tolist()  # Python floats: the same IEEE operations as numpy scalars, faster
    k0l, dkl, Ll = np.asarray(k0, float).tolist(), np.asarray(dk, float).tolist(), np.asarray(L, float).tolist()
    for i in range(len(Ll)):
        end = out[i] + k0l[i] * Ll[i] + 0.5 * dkl[i] * Ll[i] * Ll[i]
        out[i + 1] += 2.0 * math.pi * round((end - out[i + 1]) / (2.0 * math.pi))
    return np.array(out)


@dataclass(frozen=True)
class G2Spline:
    """A fitted spline: per span start pose, κ0, κ′, length. Build with :meth:`fit`."""

    waypoints: np.ndarray  # (N, 2)
    theta: np.ndarray  # (N,) node headings, unwrapped
    k0: np.ndarray  # (N-1,)
    dk: np.ndarray  # (N-1,)
    L: np.ndarray  # (N-1,)
    iterations: int = 0

    @property
    def length(self) -> float:
        return float(self.L.sum())

    @property
    def s_nodes(self) -> np.ndarray:
        return np.concatenate([[0.0], np.cumsum(self.L)])

    def node_kappa_jumps(self) -> np.ndarray:
        """|κ_end(span i-1) − κ_start(span i)| at the interior nodes."""
        ke = self.k0 + self.dk * self.L
        return np.abs(ke[:-1] - self.k0[1:])

    # ------------------------------------------------------------------ fit
    @classmethod
    def fit(
        cls,
        waypoints: Any,
        theta0: float | None = None,
        theta1: float | None = None,
        *,
        max_iter: int = 40,
        tol: float = _TOL,
    ) -> G2Spline:
        """G2 spline through ``waypoints`` (M,2). ``theta0``/``theta1``: fixed end headings, or
        ``None`` for a natural end (κ = 0). Consecutive duplicate waypoints are dropped."""
        P = np.asarray(waypoints, dtype=float)
        if P.ndim != 2 or P.shape[1] != 2:
            raise SplineError(f"waypoints must have shape (M, 2), got {P.shape}")
        if not np.all(np.isfinite(P)):
            raise SplineError("waypoints contain NaN or inf")
        if len(P) >= 2:
            keep = np.concatenate([[True], np.hypot(*np.diff(P, axis=0).T) > 1e-9])
            P = P[keep]
        if len(P) < 2:
            raise SplineError("a spline needs at least two distinct waypoints")
        for name, v in (("theta0", theta0), ("theta1", theta1)):
            if v is not None and not np.isfinite(v):
                raise SplineError(f"{name} must be finite")
        d = np.diff(P, axis=0)
        chord = _unwrap(np.arctan2(d[:, 1], d[:, 0]))
        n = len(P)
        th = np.empty(n)
        th[0] = chord[0]
        th[-1] = chord[-1]
        if n > 2:
            th[1:-1] = 0.5 * (chord[:-1] + chord[1:])
        if theta0 is not None:
            th[0] = chord[0] + wrap_array(theta0 - chord[0])
        if theta1 is not None:
            th[-1] = chord[-1] + wrap_array(theta1 - chord[-1])
        free = np.ones(n, dtype=bool)
        if theta0 is not None:
            free[0] = False
        if theta1 is not None:
            free[-1] = False
        fl = np.flatnonzero(free).tolist()
        c = ClothoidCurve()
        PL = P.tolist()
        # Newton on plain Python floats: the systems are tiny (a few waypoints), every operation is the
        # IEEE one numpy would do elementwise, so the result is bit for bit that of the array version
        lo, hi = (fl[0], fl[-1] + 1) if fl else (0, 0)  # fixed headings can only be at the ends

        def residual(tl: list[float]) -> tuple[list[float], ...]:
            ks, ke, dk, L = _spans_list(c, PL, tl[:-1], tl[1:], True)
            r = [ks[0], *[ke[i] - ks[i + 1] for i in range(n - 2)], ke[-1]]
            return [r[i] for i in fl], ks, ke, dk, L

        def jacobian(tl: list[float], ks: list[float], ke: list[float]) -> tuple[list[float], ...]:
            tp = [t + _FD for t in tl]
            ks_a, ke_a = _spans_list(c, PL, tp[:-1], tl[1:])
            ks_b, ke_b = _spans_list(c, PL, tl[:-1], tp[1:])
            dks0 = [(x - y) / _FD for x, y in zip(ks_a, ks, strict=True)]
            dke0 = [(x - y) / _FD for x, y in zip(ke_a, ke, strict=True)]
            dks1 = [(x - y) / _FD for x, y in zip(ks_b, ks, strict=True)]
            dke1 = [(x - y) / _FD for x, y in zip(ke_b, ke, strict=True)]
            lower, diag, upper = [0.0] * n, [0.0] * n, [0.0] * n  # J[i, i-1], J[i, i], J[i, i+1]
            diag[0], upper[0], diag[-1], lower[-1] = dks0[0], dks1[0], dke1[-1], dke0[-1]
            for i in range(1, n - 1):
                lower[i], diag[i], upper[i] = dke0[i - 1], dke1[i - 1] - dks0[i], -dks1[i]
            return lower[lo:hi], diag[lo:hi], upper[lo:hi]

        def clip(v: list[float]) -> list[float]:
            return [min(max(x, -0.5), 0.5) for x in v]

        it = 0
        tl = th.tolist()
        r, ks, ke, dk, L = residual(tl)
        norm = _max_abs(r) if r else 0.0
        jac: tuple[list[float], ...] | None = None
        last_ratio = 1.0
        while norm > tol:
            if it >= max_iter:
                raise SplineError(
                    f"G2 spline did not converge in {max_iter} Newton steps (residual {norm:.3g} 1/m, {n} waypoints)"
                )
            it += 1
            if jac is None or last_ratio > 0.05:
                jac = jacobian(tl, ks, ke)
            step = _thomas_list(*jac, [-x for x in r])
            if not all(math.isfinite(x) for x in step):
                raise SplineError("G2 spline: singular Newton system (step is not finite)")
            step = clip(step)
            lam = 1.0
            for _ in range(12):
                th_new = list(tl)
                for k, i in enumerate(fl):
                    th_new[i] += lam * step[k]
                r_new, ks_new, ke_new, dk_new, L_new = residual(th_new)
                norm_new = _max_abs(r_new)
                if norm_new < norm or norm_new <= tol:
                    break
                lam *= 0.5
                jac = jacobian(tl, ks, ke)  # stale Jacobian: refresh
                step = clip(_thomas_list(*jac, [-x for x in r]))
            else:
                raise SplineError(f"G2 spline: line search failed (residual {norm:.3g} 1/m)")
            last_ratio = norm_new / norm if norm > 0 else 0.0
            tl, r, ks, ke, dk, L, norm = th_new, r_new, ks_new, ke_new, dk_new, L_new, norm_new
        k0, dka, La = np.array(ks), np.array(dk), np.array(L)
        return cls(waypoints=P, theta=_continuous_headings(np.array(tl), k0, dka, La), k0=k0, dk=dka, L=La,
                   iterations=it)

    # ------------------------------------------------------------------ evaluation
    def _eval(self, s: np.ndarray) -> tuple[np.ndarray, ...]:
        """x, y, θ, κ at arc lengths s (any order) and the span index of each.

        Positions are integrated (Gauss–Legendre) between consecutive evaluation points and
        span starts (each interval lies inside one span) and summed from the span's start
        waypoint; intervals longer than _ANCHOR are split first.
        """
        s = np.asarray(s, float)
        sn = self.s_nodes
        m = len(self.L)
        order = np.argsort(s, kind="stable")
        ss = s[order]
        # evaluation grid: requested points + span starts + anchors inside long gaps
        grid = np.concatenate([ss, sn[:-1]])
        tag = np.concatenate([np.arange(len(ss)), np.full(m, -1)])
        gaps = np.diff(np.sort(grid))
        if len(gaps) and gaps.max() > _ANCHOR:
            extra = np.concatenate([np.arange(sn[j], sn[j + 1], _ANCHOR)[1:] for j in range(m)] or [np.zeros(0)])
            grid = np.concatenate([grid, extra])
            tag = np.concatenate([tag, np.full(len(extra), -1)])
        o = np.lexsort((tag, grid))  # span starts (tag -1) before samples at the same s
        grid, tag = grid[o], tag[o]
        j = np.clip(np.searchsorted(sn, grid, side="right") - 1, 0, m - 1)
        sel = tag >= 0
        t = grid - sn[j]
        start = np.concatenate([[True], j[1:] != j[:-1]])
        t_prev = np.where(start, 0.0, np.concatenate([[0.0], t[:-1]]))
        dx, dy = _quad(self.theta, self.k0, self.dk, j, t_prev, t)
        cx, cy = np.cumsum(dx), np.cumsum(dy)
        first = np.maximum.accumulate(np.where(start, np.arange(len(grid)), 0))
        bx = np.concatenate([[0.0], cx])[first]
        by = np.concatenate([[0.0], cy])[first]
        x = self.waypoints[j, 0] + (cx - bx)
        y = self.waypoints[j, 1] + (cy - by)
        out_idx = order[tag[sel]]
        X = np.empty(len(s))
        Y = np.empty(len(s))
        J = np.empty(len(s), dtype=np.int64)
        X[out_idx] = x[sel]
        Y[out_idx] = y[sel]
        J[out_idx] = j[sel]
        T = s - sn[J]
        theta = self.theta[J] + self.k0[J] * T + 0.5 * self.dk[J] * T * T
        kappa = self.k0[J] + self.dk[J] * T
        return X, Y, theta, kappa, J

    def evaluate(self, s: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        x, y, th, k, _ = self._eval(np.atleast_1d(np.asarray(s, float)))
        return x, y, th, k

    def sample(self, ds: float | None = None) -> SampledPath:
        """Samples at s = 0, ds, 2ds, ... ≤ length (θ unwrapped, κ per span)."""
        if ds is None:
            from shared.settings import get_settings

            ds = get_settings().paths.sample_ds_m
        return sample_splines([self], ds)[0][0]

    def sample_with_spans(self, ds: float) -> tuple[SampledPath, np.ndarray]:
        """:meth:`sample` and the span index of each sample."""
        return sample_splines([self], ds)[0]


def _sample_s(sp: G2Spline, ds: float) -> np.ndarray:
    """Arc lengths 0, ds, 2ds, ... ≤ the spline's length."""
    return np.arange(int(np.floor(sp.length / ds + 1e-9)) + 1) * ds


def sample_splines(splines: Sequence[G2Spline], ds: float) -> list[tuple[SampledPath, np.ndarray]]:
    """Each spline sampled at s = 0, ds, 2ds, ... ≤ its length, with the span index of each sample, in one
    vectorised pass over all of them: a spline gets bit for bit what it gets alone (every operation is
    elementwise, the running sums are per spline).

    Along a span, positions are integrated from sample to sample (the first from the span's start waypoint), each
    step at most ``ds`` ≤ ½ _ANCHOR long, so no anchors are needed."""
    if not ds > 0:
        raise SplineError(f"sampling step must be positive, got {ds}")
    if ds > 0.5 * _ANCHOR:
        out = []
        for sp in splines:
            s = _sample_s(sp, ds)
            x, y, th, k, j = sp._eval(s)
            out.append((SampledPath(s=s, x=x, y=y, theta=th, kappa=k), j))
        return out
    if not splines:
        return []
    ss, js = [], []
    for sp in splines:
        s = _sample_s(sp, ds)
        ss.append(s)
        js.append(np.searchsorted(sp.s_nodes[:-1], s, side="right") - 1)  # span starts at or before each sample
    ns = np.array([len(s) for s in ss])
    span0 = np.concatenate([[0], np.cumsum([len(sp.L) for sp in splines])[:-1]])
    S = np.concatenate(ss)
    J = np.concatenate(js) + np.repeat(span0, ns)  # span index into the concatenated spans
    SN = np.concatenate([sp.s_nodes[:-1] for sp in splines])
    TH = np.concatenate([sp.theta[:-1] for sp in splines])
    K0 = np.concatenate([sp.k0 for sp in splines])
    DK = np.concatenate([sp.dk for sp in splines])
    W = np.concatenate([sp.waypoints[:-1] for sp in splines])
    T = S - SN[J]
    first = np.ones(len(S), dtype=bool)  # the first sample of a span (spans are unique across splines)
    first[1:] = J[1:] != J[:-1]
    t_prev = np.where(first, 0.0, np.concatenate([[0.0], T[:-1]]))
    dx, dy = _quad(TH, K0, DK, J, t_prev, T)
    # running sums per spline: rows of a zero-padded matrix (a cumsum along a row adds in order, as the 1-D one)
    row = np.repeat(np.arange(len(ns)), ns)
    col = np.arange(len(S)) - np.repeat(np.concatenate([[0], np.cumsum(ns)[:-1]]), ns)
    pad = np.zeros((2, len(ns), int(ns.max())))
    pad[0, row, col] = dx
    pad[1, row, col] = dy
    cum = np.cumsum(pad, axis=2)
    cx, cy = cum[0, row, col], cum[1, row, col]
    # each span's sums start after the last sample before it (0 at a spline's start)
    f = np.maximum.accumulate(np.where(first, np.arange(len(S)), 0))
    at_start = col[f] == 0
    prev = np.maximum(f - 1, 0)
    bx = np.where(at_start, 0.0, cx[prev])
    by = np.where(at_start, 0.0, cy[prev])
    X = W[J, 0] + (cx - bx)
    Y = W[J, 1] + (cy - by)
    theta = TH[J] + K0[J] * T + 0.5 * DK[J] * T * T
    kappa = K0[J] + DK[J] * T
    out = []
    a = 0
    for s, j in zip(ss, js, strict=True):
        b = a + len(s)
        out.append((SampledPath(s=s, x=X[a:b].copy(), y=Y[a:b].copy(), theta=theta[a:b].copy(),
                                kappa=kappa[a:b].copy()), j))
        a = b
    return out
