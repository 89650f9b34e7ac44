"""G2 clothoid splines through waypoints (Bertolazzi & Frego formulation).

A spline through waypoints P0..P(N-1) is one clothoid per span, each the solution of the
G1 Hermite problem between consecutive waypoints for given node headings θ_i
(``pyclothoids`` / Clothoids C++ ``build_G1``). The headings are solved by Newton's method
so that curvature is continuous at every interior node:

    r_i = κ_end(span i-1) − κ_start(span i) = 0,   i = 1..N-2

The Jacobian is tridiagonal (span i depends only on θ_i, θ_{i+1}); its entries come from
one-sided finite differences of the G1 solution (two extra G1 solves per span) and the
banded system is solved with ``scipy.linalg.solve_banded``. End conditions: a fixed end
heading, or a natural end (κ = 0 there). Newton starts from chord bisectors and is damped
(step halving) when the residual does not decrease.

Sampling at a fixed arc-length step is vectorised: positions are integrated with 8-point
Gauss–Legendre quadrature from anchors every ``_ANCHOR`` metres along each span (exact to
~1e-13 m), headings and curvatures are closed form (θ = θ0 + κ0 t + ½ κ′ t²).

:func:`fit_collision_free` turns a roadmap polyline into a collision-free sampled path:
shortcut visible waypoints, densify long spans, fit, test every sample against the free
space shrunk by a margin, and on collision insert the middle original waypoint of the
offending span and refit (bounded retries; an unrepairable path returns ``None``).
The paper's optional ∫κ′² refinement is not implemented (headings are fixed by G2
continuity through the kept waypoints; smoothness comes from shortcutting instead).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from pyclothoids._clothoids_cpp import ClothoidCurve

from shared.planning.sampling import SampledPath

_GL_X, _GL_W = np.polynomial.legendre.leggauss(6)
_ANCHOR = 0.2  # longest interval integrated by one quadrature (m)
_FD = 1e-7  # finite-difference step for the Jacobian (rad)
_TOL = 1e-10  # curvature continuity tolerance (1/m)
_G1_TOL = 1e-12


class SplineError(ValueError):
    """The waypoints cannot be fitted (too few, non-finite, or Newton did not converge)."""


def _wrap(a: np.ndarray | float) -> Any:
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def _spans(
    c: ClothoidCurve, P: list[list[float]], th0: list[float], th1: list[float], full: bool = False
) -> tuple[np.ndarray, ...]:
    """κ_start, κ_end (and, with ``full``, κ′ and length) of every span's G1 clothoid."""
    build, kS, kE = c.build_G1, c.KappaStart, c.KappaEnd
    m = len(P) - 1
    ks = [0.0] * m
    ke = [0.0] * m
    if full:
        dk = [0.0] * m
        L = [0.0] * m
        for j in range(m):
            a, b = P[j], P[j + 1]
            build(a[0], a[1], th0[j], b[0], b[1], th1[j], _G1_TOL)
            ks[j] = kS()
            ke[j] = kE()
            dk[j] = c.dk()
            L[j] = c.length()
        return np.array(ks), np.array(ke), np.array(dk), np.array(L)
    for j in range(m):
        a, b = P[j], P[j + 1]
        build(a[0], a[1], th0[j], b[0], b[1], th1[j], _G1_TOL)
        ks[j] = kS()
        ke[j] = kE()
    return np.array(ks), np.array(ke)


def self_jacobian(
    c: ClothoidCurve, PL: list[list[float]], th: np.ndarray, ks: np.ndarray, ke: np.ndarray, n: int, fi: np.ndarray
) -> tuple[list[float], list[float], list[float]]:
    """Tridiagonal Jacobian of the node residuals w.r.t. the free headings (forward differences):
    (sub-diagonal, diagonal, super-diagonal) restricted to the free nodes."""
    tl = th.tolist()
    tp = (th + _FD).tolist()
    ks_a, ke_a = _spans(c, PL, tp[:-1], tl[1:])
    ks_b, ke_b = _spans(c, PL, tl[:-1], tp[1:])
    dks0, dke0 = (ks_a - ks) / _FD, (ke_a - ke) / _FD
    dks1, dke1 = (ks_b - ks) / _FD, (ke_b - ke) / _FD
    diag = np.empty(n)
    lower = np.zeros(n)  # J[i, i-1]
    upper = np.zeros(n)  # J[i, i+1]
    diag[0] = dks0[0]
    upper[0] = dks1[0]
    diag[-1] = dke1[-1]
    lower[-1] = dke0[-1]
    if n > 2:
        lower[1:-1] = dke0[:-1]
        diag[1:-1] = dke1[:-1] - dks0[1:]
        upper[1:-1] = -dks1[1:]
    lo, hi = int(fi[0]), int(fi[-1]) + 1  # fixed headings can only be at the ends
    return lower[lo:hi].tolist(), diag[lo:hi].tolist(), upper[lo:hi].tolist()


def _thomas(a: list[float], b: list[float], c: list[float], d: list[float]) -> np.ndarray:
    """Solve a tridiagonal system (a: sub-diagonal with a[0] unused, b: diagonal, c: super)."""
    n = len(b)
    cp = [0.0] * n
    dp = [0.0] * n
    beta = b[0]
    if beta == 0.0:
        return np.full(n, np.nan)
    cp[0] = c[0] / beta
    dp[0] = d[0] / beta
    for i in range(1, n):
        beta = b[i] - a[i] * cp[i - 1]
        if beta == 0.0:
            return np.full(n, np.nan)
        cp[i] = c[i] / beta
        dp[i] = (d[i] - a[i] * dp[i - 1]) / beta
    x = [0.0] * n
    x[-1] = dp[-1]
    for i in range(n - 2, -1, -1):
        x[i] = dp[i] - cp[i] * x[i + 1]
    return np.array(x)


def _continuous_headings(th: np.ndarray, k0: np.ndarray, dk: np.ndarray, L: np.ndarray) -> np.ndarray:
    """Node headings on the branch each span really turns to: a span may turn by more than π
    (a loop forced by fixed end headings), so node i+1 gets the multiple of 2π that puts it at
    span i's own end heading θ_i + κ0·L + κ′·L²/2 (values unchanged modulo 2π)."""
    out = np.asarray(th, float).copy()
    for i in range(len(L)):
        end = out[i] + k0[i] * L[i] + 0.5 * dk[i] * L[i] * L[i]
        out[i + 1] += 2.0 * math.pi * round((end - out[i + 1]) / (2.0 * math.pi))
    return out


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
        chord = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
        n = len(P)
        th = np.empty(n)
        th[0] = chord[0]
        th[-1] = chord[-1]
        if n > 2:
            th[1:-1] = 0.5 * (chord[:-1] + chord[1:])
        if theta0 is not None:
            th[0] = chord[0] + _wrap(theta0 - chord[0])
        if theta1 is not None:
            th[-1] = chord[-1] + _wrap(theta1 - chord[-1])
        free = np.ones(n, dtype=bool)
        if theta0 is not None:
            free[0] = False
        if theta1 is not None:
            free[-1] = False
        fi = np.flatnonzero(free)
        c = ClothoidCurve()

        PL = P.tolist()

        def residual(th: np.ndarray, full: bool = False) -> tuple[np.ndarray, ...]:
            tl = th.tolist()
            out = _spans(c, PL, tl[:-1], tl[1:], full)
            ks, ke = out[0], out[1]
            r = np.empty(n)
            r[0] = ks[0]
            r[-1] = ke[-1]
            r[1:-1] = ke[:-1] - ks[1:]
            return (r[fi], *out)

        it = 0
        r, ks, ke, dk, L = residual(th, True)
        norm = np.max(np.abs(r)) if len(r) else 0.0
        jac: tuple[list[float], list[float], list[float]] | None = None
        last_ratio = 1.0
        while norm > tol:
            if it >= max_iter:
                raise SplineError(
                    f"G2 spline did not converge in {max_iter} Newton steps (residual {norm:.3g} 1/m, {n} waypoints)"
                )
            it += 1
            if jac is None or last_ratio > 0.05:
                jac = self_jacobian(c, PL, th, ks, ke, n, fi)
            step = _thomas(*jac, (-r).tolist())
            if not np.all(np.isfinite(step)):
                raise SplineError("G2 spline: singular Newton system (step is not finite)")
            step = np.clip(step, -0.5, 0.5)
            lam = 1.0
            for _ in range(12):
                th_new = th.copy()
                th_new[fi] += lam * step
                r_new, ks_new, ke_new, dk_new, L_new = residual(th_new, True)
                norm_new = np.max(np.abs(r_new))
                if norm_new < norm or norm_new <= tol:
                    break
                lam *= 0.5
                jac = self_jacobian(c, PL, th, ks, ke, n, fi)  # stale Jacobian: refresh
                step = np.clip(_thomas(*jac, (-r).tolist()), -0.5, 0.5)
            else:
                raise SplineError(f"G2 spline: line search failed (residual {norm:.3g} 1/m)")
            last_ratio = norm_new / norm if norm > 0 else 0.0
            th, r, ks, ke, dk, L, norm = th_new, r_new, ks_new, ke_new, dk_new, L_new, norm_new
        k0 = np.asarray(ks, float)
        return cls(waypoints=P, theta=_continuous_headings(th, k0, np.asarray(dk, float), np.asarray(L, float)),
                   k0=k0, dk=dk, L=L, iterations=it)

    # ------------------------------------------------------------------ evaluation
    def _eval(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """x, y, θ, κ at arc lengths s and the span index of each.

        Positions are integrated (Gauss–Legendre) between consecutive evaluation points and
        span starts (each interval lies inside one span) and summed from the span's start
        waypoint; intervals longer than _ANCHOR are split first.
        """
        s = np.asarray(s, float)
        order = np.argsort(s, kind="stable")
        ss = s[order]
        sn = self.s_nodes
        m = len(self.L)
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
        t = grid - sn[j]
        start = np.concatenate([[True], j[1:] != j[:-1]])
        t_prev = np.where(start, 0.0, np.concatenate([[0.0], t[:-1]]))
        dx, dy = self._quad(j, t_prev, t)
        cx, cy = np.cumsum(dx), np.cumsum(dy)
        first = np.maximum.accumulate(np.where(start, np.arange(len(grid)), 0))
        bx = np.concatenate([[0.0], cx])[first]
        by = np.concatenate([[0.0], cy])[first]
        x = self.waypoints[j, 0] + (cx - bx)
        y = self.waypoints[j, 1] + (cy - by)
        sel = tag >= 0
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

    def _quad(self, j: np.ndarray, ta: np.ndarray, tb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """∫ cos θ, ∫ sin θ over [ta, tb] of span j (Gauss–Legendre)."""
        half = 0.5 * (tb - ta)
        mid = 0.5 * (tb + ta)
        tq = mid[:, None] + half[:, None] * _GL_X[None, :]
        th = self.theta[j][:, None] + (self.k0[j][:, None] + 0.5 * self.dk[j][:, None] * tq) * tq
        return half * (np.cos(th) @ _GL_W), half * (np.sin(th) @ _GL_W)

    def evaluate(self, s: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        x, y, th, k, _ = self._eval(np.atleast_1d(np.asarray(s, float)))
        return x, y, th, k

    def sample(self, ds: float | None = None) -> SampledPath:
        """Samples at s = 0, ds, 2ds, ... ≤ length (θ unwrapped, κ per span)."""
        if ds is None:
            from shared.settings import get_settings

            ds = get_settings().paths.sample_ds_m
        if not ds > 0:
            raise SplineError(f"sampling step must be positive, got {ds}")
        n = int(np.floor(self.length / ds + 1e-9)) + 1
        s = np.arange(n) * ds
        x, y, th, k, _ = self._eval(s)
        return SampledPath(s=s, x=x, y=y, theta=th, kappa=k)

    def sample_with_spans(self, ds: float) -> tuple[SampledPath, np.ndarray]:
        n = int(np.floor(self.length / ds + 1e-9)) + 1
        s = np.arange(n) * ds
        x, y, th, k, j = self._eval(s)
        return SampledPath(s=s, x=x, y=y, theta=th, kappa=k), j


# ---------------------------------------------------------------------- collision-free fitting
@dataclass
class FitStats:
    repairs: int = 0
    reason: str = ""
    kappa_jump: float = 0.0  # max |κ jump| at the nodes of the returned spline (1/m)


def shortcut(points: np.ndarray, *visible: Any, ends: Any = None) -> np.ndarray:
    """Indices of a greedy shortcut of a polyline: from each kept point jump to the farthest
    later point whose straight segment the first test ``visible(p0s, p1s) -> bool array``
    accepts (then the second test, ...); when none does, keep the next point (the original
    edge). ``ends``: a (weaker) test used for segments that start or end at the first / last
    point (start and goal may lie closer to walls than the comfort clearance)."""
    n = len(points)
    keep = [0]
    i = 0
    while i < n - 1:
        cand = np.arange(i + 2, n)
        j = i + 1
        if len(cand):
            p0 = np.repeat(points[i][None], len(cand), 0)
            for tier, vis in enumerate(visible):
                ok = vis(p0, points[cand])
                if ends is not None and tier == 0:
                    if i == 0:
                        ok = ends(p0, points[cand])
                    elif not ok[-1]:
                        ok[-1] = bool(ends(p0[-1:], points[-1:])[0])
                if ok.any():
                    j = int(cand[np.flatnonzero(ok)[-1]])
                    break
        keep.append(j)
        i = j
    return np.asarray(keep, dtype=np.int64)


def _split_spans(P: np.ndarray, dense: np.ndarray, max_len: float) -> tuple[np.ndarray, np.ndarray]:
    """Insert points on the chords of the spans flagged in ``dense`` so that none exceeds
    max_len; returns the points and, per output span, the index of the input span."""
    d = np.hypot(*np.diff(P, axis=0).T)
    parts = np.where(dense, np.maximum(np.ceil(d / max_len - 1e-9).astype(np.int64), 1), 1)
    owner = np.repeat(np.arange(len(parts)), parts)
    start = np.concatenate([[0], np.cumsum(parts)[:-1]])
    f = ((np.arange(len(owner)) - start[owner] + 1) / parts[owner])[:, None]
    pts = P[owner] + f * (P[owner + 1] - P[owner])
    pts[np.cumsum(parts) - 1] = P[1:]  # exact original waypoints
    return np.concatenate([P[:1], pts]), owner


def _densify(P: np.ndarray, max_len: float) -> tuple[np.ndarray, np.ndarray]:
    return _split_spans(P, np.ones(len(P) - 1, dtype=bool), max_len)


def fit_collision_free(
    waypoints: Any,
    fmap: Any,
    *,
    theta0: float | None = None,
    theta1: float | None = None,
    ds: float | None = None,
    margin: float | None = None,
    shortcut_clearance: float | None = None,
    roadmap_clearance: float | None = None,
    densify: float | None = None,
    lazy_densify: bool | None = None,
    max_repairs: int | None = None,
    jitter: float = 0.0,
    rng: np.random.Generator | None = None,
    max_swing: float | None = None,
    stats: FitStats | None = None,
    return_spline: bool = False,
) -> Any:
    """Collision-free G2 path along a roadmap polyline, sampled at ``ds``; ``None`` if the path
    cannot be repaired within ``max_repairs`` (the reason is put in ``stats``).

    Steps: (1) shortcut: drop waypoints while the straight segment keeps ``shortcut_clearance``
    from walls (else ``roadmap_clearance``); (2) optional ``jitter``: move each interior kept
    waypoint by N(0, jitter²) per axis when its segments stay inside the roadmap's free space
    (varies the turns of generated paths); (3) densify spans longer than ``densify`` on their
    chords — all spans, or with ``lazy_densify`` only spans that collided; (4) fit, sample,
    test every sample against free space shrunk by ``margin`` and (``max_swing`` > 0) its
    distance to the chord of its span (no wide swings); (5) on collision densify /
    split the offending span at its middle original waypoint and refit.
    """
    from shared.planning.prm import free_space_checker
    from shared.settings import get_settings

    cfg = get_settings().paths
    ds = cfg.sample_ds_m if ds is None else ds
    margin = cfg.check_margin_m if margin is None else margin
    shortcut_clearance = cfg.shortcut_clearance_m if shortcut_clearance is None else shortcut_clearance
    roadmap_clearance = get_settings().prm.clearance_m if roadmap_clearance is None else roadmap_clearance
    densify = cfg.densify_m if densify is None else densify
    lazy_densify = cfg.lazy_densify if lazy_densify is None else lazy_densify
    max_repairs = cfg.max_repairs if max_repairs is None else max_repairs
    max_swing = cfg.max_swing_m if max_swing is None else max_swing
    stats = stats if stats is not None else FitStats()

    P0 = np.asarray(waypoints, float)
    if P0.ndim != 2 or len(P0) < 2:
        stats.reason = "too_few_waypoints"
        return None
    check = free_space_checker(fmap, margin)
    comfy = free_space_checker(fmap, shortcut_clearance)
    road = free_space_checker(fmap, roadmap_clearance)
    keys = list(shortcut(P0, comfy.visible, road.visible, ends=road.visible))
    P0 = P0.copy()
    if jitter > 0 and rng is not None and len(keys) > 2:
        for k in range(1, len(keys) - 1):
            q = P0[keys[k]] + rng.normal(0.0, jitter, 2)
            a, b = P0[keys[k - 1]], P0[keys[k + 1]]
            if road.visible(np.array([a, q]), np.array([q, b])).all():
                P0[keys[k]] = q
    orig = list(P0)
    dense = [not lazy_densify] * (len(keys) - 1)
    for attempt in range(max_repairs + 1):
        K = np.asarray(orig)[keys]
        D, owner = _split_spans(K, np.asarray(dense, dtype=bool), densify)
        try:
            sp = G2Spline.fit(D, theta0, theta1)
        except SplineError:
            stats.reason = "spline_not_converged"
            if attempt == max_repairs:
                return None
            lens = np.hypot(*np.diff(K, axis=0).T)
            bad = [int(np.argmax(lens))]
        else:
            path, span = sp.sample_with_spans(ds)
            inside = check.inside(path.x, path.y)
            ks = owner[span]
            # near-wall samples on a span whose chord keeps the comfort clearance: the spline
            # swung towards a wall that the roadmap route avoids -> treat as a collision
            chord_ok = comfy.visible(K[:-1], K[1:])
            if chord_ok.any():
                inside &= ~chord_ok[ks] | comfy.inside(path.x, path.y)
            if max_swing > 0:  # spans that swing far off their chord count as colliding
                a, b = K[ks], K[ks + 1]
                ab = b - a
                q = np.column_stack([path.x, path.y]) - a
                u = np.clip(np.einsum("ij,ij->i", q, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18), 0, 1)
                dev = np.hypot(*(q - u[:, None] * ab).T)
                inside &= dev <= max_swing
            if inside.all():
                stats.repairs = attempt
                stats.reason = ""
                jumps = sp.node_kappa_jumps()
                stats.kappa_jump = float(jumps.max()) if len(jumps) else 0.0
                return (path, sp) if return_spline else path
            stats.reason = "collision"
            if attempt == max_repairs:
                return None
            bad = sorted(set(owner[np.unique(span[~inside])].tolist()))
        # repair each offending key span: densify it first (lazy mode), else split it at its
        # middle original waypoint (or at its midpoint when it is one original roadmap edge)
        for kspan in reversed(bad):
            a, b = keys[kspan], keys[kspan + 1]
            if not dense[kspan] and np.hypot(*(orig[b] - orig[a])) > densify:
                dense[kspan] = True
                continue
            if b - a > 1:
                keys.insert(kspan + 1, (a + b) // 2)
            else:
                orig.insert(b, 0.5 * (orig[a] + orig[b]))
                keys = [k if k < b else k + 1 for k in keys]
                keys.insert(kspan + 1, b)
            dense.insert(kspan + 1, dense[kspan])
    return None
