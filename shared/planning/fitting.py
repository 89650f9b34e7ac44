"""Collision-free fitting: a roadmap polyline → a G2 clothoid path that stays in free space.

:func:`fit_collision_free` shortcuts visible waypoints (:func:`shortcut`), densifies long spans,
fits a :class:`~shared.planning.clothoid_spline.G2Spline`, tests every sample against the free
space shrunk by a margin, and on collision inserts the middle original waypoint of the offending
span and refits (bounded retries; an unrepairable path returns ``None``, the reason in
:class:`FitStats`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from shared.planning.clothoid_spline import G2Spline, SplineError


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
                if ends is not None and tier == 0 and i == 0:  # from the first point: the ends test alone
                    ok = ends(p0, points[cand])
                else:
                    ok = vis(p0, points[cand])
                if ends is not None and tier == 0 and i > 0 and not ok[-1]:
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
