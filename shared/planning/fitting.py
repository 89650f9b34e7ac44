"""Collision-free fitting: a roadmap polyline → a G2 clothoid path that stays in free space.

:func:`fit_collision_free` shortcuts visible waypoints (:func:`shortcut`), densifies long spans,
fits a :class:`~shared.planning.clothoid_spline.G2Spline`, tests every sample against the free
space shrunk by a margin, and on collision inserts the middle original waypoint of the offending
span and refits (bounded retries; an unrepairable path returns ``None``, the reason in
:class:`FitStats`). :func:`fit_collision_free_many` fits several polylines in step (path generation fits a
chunk's routes at once): each free-space test and each sampling pass is asked once for all of them, and each
polyline gets bit for bit what it gets alone.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from shared.planning.clothoid_spline import G2Spline, SplineError, sample_splines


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
    return shortcut_many([points], *visible, ends=ends)[0]


def _ask(test: Any, p0: list[np.ndarray], p1: list[np.ndarray]) -> list[np.ndarray]:
    """``test`` on several groups of segments in one call (its answer is per segment), split back by group."""
    if not p0:
        return []
    ok = test(np.concatenate(p0), np.concatenate(p1))
    return np.split(ok, np.cumsum([len(a) for a in p0])[:-1])


def shortcut_many(polylines: Sequence[np.ndarray], *visible: Any, ends: Any = None) -> list[np.ndarray]:
    """:func:`shortcut` of several polylines at once: they advance in step, and each step asks every test once
    for the candidate segments of all of them (a polyline gets what it gets alone: the tests are per segment)."""
    pts = [np.asarray(p, float) for p in polylines]
    keep = [[0] for _ in pts]
    cur = [0] * len(pts)
    live = [k for k, p in enumerate(pts) if len(p) > 1]
    while live:
        jump = {k: cur[k] + 1 for k in live}  # the original edge, unless a test accepts a farther point
        need = [k for k in live if cur[k] + 2 < len(pts[k])]
        for tier, vis in enumerate(visible):
            if not need:
                break
            oks: dict[int, np.ndarray] = {}
            groups = ([(ends, [k for k in need if cur[k] == 0]), (vis, [k for k in need if cur[k] > 0])]
                      if ends is not None and tier == 0 else [(vis, need)])
            for test, ks in groups:  # from the first point: the ends test alone
                cand = [pts[k][cur[k] + 2:] for k in ks]
                got = _ask(test, [np.repeat(pts[k][cur[k]][None], len(c), 0) for k, c in zip(ks, cand, strict=True)], cand)
                oks.update(zip(ks, got, strict=True))
            if ends is not None and tier == 0:  # a segment to the last point: the ends test where vis refused
                fix = [k for k in need if cur[k] > 0 and not oks[k][-1]]
                for k, v in zip(fix, _ask(ends, [pts[k][cur[k]][None] for k in fix], [pts[k][-1:] for k in fix]),
                                strict=True):
                    oks[k][-1] = bool(v[0])
            left = []
            for k in need:
                hit = np.flatnonzero(oks[k])
                if len(hit):
                    jump[k] = cur[k] + 2 + int(hit[-1])
                else:
                    left.append(k)
            need = left
        for k in live:
            keep[k].append(jump[k])
            cur[k] = jump[k]
        live = [k for k in live if cur[k] < len(pts[k]) - 1]
    return [np.asarray(kp, dtype=np.int64) for kp in keep]


def _split_spans(P: np.ndarray, dense: np.ndarray, max_len: float) -> tuple[np.ndarray, np.ndarray]:
    """Insert points on the chords of the spans flagged in ``dense`` so that none exceeds
    max_len; returns the points and, per output span, the index of the input span."""
    if not dense.any():  # nothing to split (what the general code below returns then)
        return P.copy(), np.arange(len(P) - 1, dtype=np.int64)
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


@dataclass
class FitRequest:
    """One polyline to fit (:func:`fit_collision_free_many`): fixed end headings or None (natural end), the
    generator that draws its jitter (None: no jitter), the statistics it fills in."""

    waypoints: Any
    theta0: float | None = None
    theta1: float | None = None
    rng: np.random.Generator | None = None
    stats: FitStats = field(default_factory=FitStats)


def fit_collision_free(
    waypoints: Any,
    fmap: Any,
    *,
    theta0: float | None = None,
    theta1: float | None = None,
    rng: np.random.Generator | None = None,
    stats: FitStats | None = None,
    **options: Any,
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
    ``options``: those of :func:`fit_collision_free_many`.
    """
    req = FitRequest(waypoints, theta0, theta1, rng, stats if stats is not None else FitStats())
    return fit_collision_free_many([req], fmap, **options)[0]


class _Fit:
    """A polyline being fitted: its kept waypoints (indices into ``orig``), which key spans are densified."""

    def __init__(self, req: FitRequest, P0: np.ndarray, keys: list[int], lazy: bool) -> None:
        self.req = req
        self.orig = list(P0)
        self.keys = keys
        self.dense = [not lazy] * (len(keys) - 1)
        self.result: Any = None
        self.done = False

    def finish(self, result: Any) -> None:
        self.result, self.done = result, True

    def repair(self, bad: list[int], densify: float) -> None:
        """Each offending key span densified first (lazy mode), else split at its middle original waypoint (or at
        its midpoint when it is one original roadmap edge)."""
        keys, orig, dense = self.keys, self.orig, self.dense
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
        self.keys = keys


def fit_collision_free_many(
    requests: Sequence[FitRequest],
    fmap: Any,
    *,
    ds: float | None = None,
    margin: float | None = None,
    shortcut_clearance: float | None = None,
    roadmap_clearance: float | None = None,
    densify: float | None = None,
    lazy_densify: bool | None = None,
    max_repairs: int | None = None,
    jitter: float = 0.0,
    max_swing: float | None = None,
    return_spline: bool = False,
) -> list[Any]:
    """:func:`fit_collision_free` of several polylines at once, a result per request (the path, or
    (path, spline) with ``return_spline``; None when unrepairable). They advance in step: each shortcut step,
    jitter step and fitting round asks the free-space tests once for all of them and samples their splines in one
    pass, so the per-call cost is shared; a polyline gets bit for bit what it gets alone (every test and every
    sample is computed on its own). Parameters default to the ``paths`` settings (``roadmap_clearance``: the
    roadmap's ``prm.clearance_m``)."""
    from shared.planning.free_space import free_space_checker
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

    check = free_space_checker(fmap, margin)
    comfy = free_space_checker(fmap, shortcut_clearance)
    road = free_space_checker(fmap, roadmap_clearance)
    polylines = [np.asarray(req.waypoints, float) for req in requests]
    valid = [i for i, P in enumerate(polylines) if P.ndim == 2 and len(P) >= 2]
    for i in sorted(set(range(len(requests))) - set(valid)):
        requests[i].stats.reason = "too_few_waypoints"
    cut = shortcut_many([polylines[i] for i in valid], comfy.visible, road.visible, ends=road.visible)
    fits: list[_Fit | None] = [None] * len(requests)
    for i, keys in zip(valid, cut, strict=True):
        fits[i] = _Fit(requests[i], polylines[i].copy(), keys.tolist(), lazy_densify)
    live = [f for f in fits if f is not None]
    if jitter > 0:
        _jitter([f for f in live if f.req.rng is not None and len(f.keys) > 2], jitter, road)
    for attempt in range(max_repairs + 1):
        fitted = []
        for f in (f for f in live if not f.done):
            K = np.asarray(f.orig)[f.keys]
            D, owner = _split_spans(K, np.asarray(f.dense, dtype=bool), densify)
            try:
                sp = G2Spline.fit(D, f.req.theta0, f.req.theta1)
            except SplineError:
                f.req.stats.reason = "spline_not_converged"
                if attempt == max_repairs:
                    f.finish(None)
                else:
                    f.repair([int(np.argmax(np.hypot(*np.diff(K, axis=0).T)))], densify)
                continue
            fitted.append((f, K, owner, sp))
        if not fitted:
            continue
        sampled = sample_splines([sp for *_, sp in fitted], ds)
        verdicts = _inside(check, comfy, max_swing, [(K, owner[span], path) for (_, K, owner, _), (path, span)
                                                     in zip(fitted, sampled, strict=True)])
        for (f, _K, owner, sp), (path, span), inside in zip(fitted, sampled, verdicts, strict=True):
            st = f.req.stats
            if inside.all():
                st.repairs = attempt
                st.reason = ""
                jumps = sp.node_kappa_jumps()
                st.kappa_jump = float(jumps.max()) if len(jumps) else 0.0
                f.finish((path, sp) if return_spline else path)
                continue
            st.reason = "collision"
            if attempt == max_repairs:
                f.finish(None)
            else:
                f.repair(sorted(set(owner[np.unique(span[~inside])].tolist())), densify)
    return [None if f is None else f.result for f in fits]


def _jitter(fits: list[_Fit], jitter: float, road: Any) -> None:
    """Each interior kept waypoint moved by N(0, jitter²) per axis when its two segments stay in the roadmap's
    free space, in order along each polyline (the next one's segments start at the moved point)."""
    for k in range(1, max((len(f.keys) for f in fits), default=0) - 1):
        step = [f for f in fits if k < len(f.keys) - 1]
        moved = [f.orig[f.keys[k]] + f.req.rng.normal(0.0, jitter, 2) for f in step]  # type: ignore[union-attr]
        p0 = [np.array([f.orig[f.keys[k - 1]], q]) for f, q in zip(step, moved, strict=True)]
        p1 = [np.array([q, f.orig[f.keys[k + 1]]]) for f, q in zip(step, moved, strict=True)]
        for f, q, ok in zip(step, moved, _ask(road.visible, p0, p1), strict=True):
            if ok.all():
                f.orig[f.keys[k]] = q


def _inside(check: Any, comfy: Any, max_swing: float,
            items: list[tuple[np.ndarray, np.ndarray, Any]]) -> list[np.ndarray]:
    """Per (key waypoints K, key span of each sample, sampled path): which samples pass — inside the free space
    shrunk by the margin; on a key span whose chord keeps the comfort clearance, also inside that (the spline
    swung towards a wall the roadmap route avoids); with ``max_swing`` > 0, within it of their span's chord."""
    n = np.array([len(p.x) for _, _, p in items])
    x = np.concatenate([p.x for _, _, p in items])
    y = np.concatenate([p.y for _, _, p in items])
    inside = check.inside(x, y)
    chord_ok = comfy.visible(np.concatenate([K[:-1] for K, _, _ in items]), np.concatenate([K[1:] for K, _, _ in items]))
    spans = np.array([len(K) - 1 for K, _, _ in items])
    ks = np.concatenate([ks for _, ks, _ in items])
    sk = ks + np.repeat(np.concatenate([[0], np.cumsum(spans)[:-1]]), n)  # into the concatenated key spans
    if chord_ok.any():
        inside &= ~chord_ok[sk] | comfy.inside(x, y)
    if max_swing > 0:  # spans that swing far off their chord count as colliding
        K = np.concatenate([K for K, _, _ in items])
        kr = ks + np.repeat(np.concatenate([[0], np.cumsum(spans + 1)[:-1]]), n)  # into the concatenated waypoints
        a, b = K[kr], K[kr + 1]
        ab = b - a
        q = np.column_stack([x, y]) - a
        u = np.clip(np.einsum("ij,ij->i", q, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18), 0, 1)
        dev = np.hypot(*(q - u[:, None] * ab).T)
        inside &= dev <= max_swing
    return np.split(inside, np.cumsum(n)[:-1])
