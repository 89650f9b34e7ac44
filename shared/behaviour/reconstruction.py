"""Live path reconstruction: a stream of poses → the latest eq. (3) window.

Pipeline per pose (t, x, y[, θ]), at any rate from 2.5 Hz to 100 Hz:

1. drop the pose if it is closer than ``min_step`` (5 cm) to the last kept one; restart the
   path if it jumped farther than ``max_gap`` or came more than ``max_dt`` after it;
2. extend the raw polyline and resample it by arc length every δs (linear interpolation;
   sample k sits at raw arc length k·δs, its time is interpolated too);
3. smooth with a centred Savitzky–Golay fit of x(s) and y(s) over ``smooth_span`` metres
   (order 3): the fit gives x, y, x', y', x'', y'' at the span's centre, hence
   θ = atan2(y', x') and κ = (x'y'' − y'x'') / (x'² + y'²)^{3/2};
4. once n smoothed samples exist, the newest n form the window
   (:func:`shared.behaviour.windows.window_features`, the same function as offline).

A smoothed sample needs half a span of path after it, so windows trail the newest pose by
``smooth_span / 2`` of arc length. Memory is bounded (a span of resampled points and n
smoothed samples); work per pose is O(1) amortised (a pose adds at most max_gap/δs samples,
each costing one fixed-size dot product).

The pose heading θ, if given, is not used for the geometry: the features need the path's
own tangent, which the walker's heading only approximates (it can rotate in place).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from scipy.signal import savgol_coeffs

from shared.behaviour.windows import window_features


class ReconstructionError(ValueError):
    """Bad parameters or a non-finite pose."""


@dataclass(frozen=True)
class Window:
    """The latest window: features (5, n) float32, arc length ``s`` and (interpolated) time
    ``t_sample`` of its last sample, the time ``t`` of the pose that completed it, and the
    last sample's position ``x``, ``y``."""

    features: np.ndarray
    s: float
    t: float
    x: float
    y: float
    t_sample: float
    ds: float = 0.1

    @property
    def start_s(self) -> float:
        """Arc length of the window's first sample."""
        return self.s - (self.features.shape[1] - 1) * self.ds

    @property
    def start_xy(self) -> tuple[float, float]:
        return self.x - float(self.features[0, -1]), self.y - float(self.features[1, -1])


class PathReconstructor:
    """``push(t, x, y, theta=None) -> Window | None``; ``reset()``. Parameters default to settings.windows."""

    def __init__(
        self,
        n: int | None = None,
        ds: float | None = None,
        *,
        min_step: float | None = None,
        smooth_span: float | None = None,
        smooth_order: int | None = None,
        max_gap: float | None = None,
        max_dt: float | None = None,
    ) -> None:
        from shared.settings import get_settings

        w = get_settings().windows
        self.n = int(w.n if n is None else n)
        self.ds = float(w.ds_m if ds is None else ds)
        self.min_step = float(w.min_step_m if min_step is None else min_step)
        span = float(w.smooth_span_m if smooth_span is None else smooth_span)
        order = int(w.smooth_order if smooth_order is None else smooth_order)
        self.max_gap = float(w.max_gap_m if max_gap is None else max_gap)
        self.max_dt = float(w.max_dt_s if max_dt is None else max_dt)
        self.pause_m = max(5 * self.min_step, 0.25)
        if self.n < 2 or self.ds <= 0 or self.min_step < 0 or self.max_gap <= 0 or self.max_dt <= 0:
            raise ReconstructionError(
                f"invalid parameters: n={self.n}, ds={self.ds}, min_step={self.min_step}, max_gap={self.max_gap}, "
                f"max_dt={self.max_dt}"
            )
        half = max(1, int(round(span / (2 * self.ds))))
        self.half = half
        self.span_len = 2 * half + 1
        if order >= self.span_len:
            raise ReconstructionError(f"smoothing order {order} needs a span of more than {order} samples (span {span} m)")
        self.smooth_span = (self.span_len - 1) * self.ds
        self.order = order
        # rows: value, first and second derivative (per metre) at the span's centre
        self._coef = np.stack(
            [savgol_coeffs(self.span_len, order, deriv=d, delta=self.ds, use="dot") for d in (0, 1, 2)]
        )
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget the path (next pose starts a new one)."""
        self._last: tuple[float, float, float] | None = None  # last kept raw pose (t, x, y)
        self._s_raw = 0.0  # raw polyline arc length at the last kept pose
        self._next_s = 0.0  # arc length of the next resampled point
        self._rx: deque[float] = deque(maxlen=self.span_len)
        self._ry: deque[float] = deque(maxlen=self.span_len)
        self._rt: deque[float] = deque(maxlen=self.span_len)
        self._rs: deque[float] = deque(maxlen=self.span_len)
        # smoothed samples (x, y, θ, κ, s, t): n for the window plus what one pose can add
        self._sm: deque[tuple[float, float, float, float, float, float]] = deque(
            maxlen=self.n + int(math.ceil(self.max_gap / self.ds)) + 2
        )
        self._count = 0
        self._t_pose = math.nan
        self.poses = 0
        self.kept = 0
        self.resets = 0

    @property
    def arc_length(self) -> float:
        """Raw arc length since the last reset."""
        return self._s_raw

    # ------------------------------------------------------------------ input
    def push(self, t: float, x: float, y: float, theta: float | None = None) -> Window | None:
        """Add one pose; returns the newest window if this pose completed at least one, else None."""
        m = self._extend(t, x, y)
        return self._window(0) if m else None

    def push_all(self, t: float, x: float, y: float, theta: float | None = None) -> list[Window]:
        """Add one pose; returns every window it completed (oldest first)."""
        m = self._extend(t, x, y)
        return [w for j in range(m - 1, -1, -1) if (w := self._window(j)) is not None]

    def latest(self) -> Window | None:
        """The newest window so far (None until enough path exists)."""
        return self._window(0)

    # ------------------------------------------------------------------ internals
    def _extend(self, t: float, x: float, y: float) -> int:
        """Add a pose; returns how many new smoothed samples it produced."""
        t, x, y = float(t), float(x), float(y)
        if not (math.isfinite(t) and math.isfinite(x) and math.isfinite(y)):
            raise ReconstructionError(f"non-finite pose t={t}, x={x}, y={y}")
        self.poses += 1
        if self._last is None:
            self._start(t, x, y)
            return 0
        lt, lx, ly = self._last
        if t < lt:
            return 0  # out of order: ignore
        d = math.hypot(x - lx, y - ly)
        # a long silence only restarts the path if the walker moved meanwhile (a pause keeps it)
        if d > self.max_gap or (t - lt > self.max_dt and d > self.pause_m):
            self.resets += 1
            self._start(t, x, y)
            return 0
        if d < self.min_step:
            return 0
        self.kept += 1
        s0, s1 = self._s_raw, self._s_raw + d
        m = 0
        while self._next_s <= s1 + 1e-12:
            u = (self._next_s - s0) / d
            m += self._add_sample(lx + u * (x - lx), ly + u * (y - ly), lt + u * (t - lt), self._next_s)
            self._next_s += self.ds
        self._s_raw = s1
        self._last = (t, x, y)
        self._t_pose = t
        return m

    def _start(self, t: float, x: float, y: float) -> None:
        resets, poses = self.resets, self.poses
        self.reset()
        self.resets, self.poses = resets, poses
        self.kept = 1
        self._last = (t, x, y)
        self._t_pose = t
        self._add_sample(x, y, t, 0.0)
        self._next_s = self.ds

    def _add_sample(self, x: float, y: float, ts: float, s: float) -> int:
        self._rx.append(x)
        self._ry.append(y)
        self._rt.append(ts)
        self._rs.append(s)
        if len(self._rx) < self.span_len:
            return 0
        c = self._coef
        xv = c @ np.fromiter(self._rx, float, self.span_len)
        yv = c @ np.fromiter(self._ry, float, self.span_len)
        dx, dy, ddx, ddy = xv[1], yv[1], xv[2], yv[2]
        sp2 = dx * dx + dy * dy
        if sp2 < 1e-12:
            return 0
        theta = math.atan2(dy, dx)
        kappa = (dx * ddy - dy * ddx) / sp2**1.5
        self._sm.append((xv[0], yv[0], theta, kappa, self._rs[self.half], self._rt[self.half]))
        self._count += 1
        return 1

    def _window(self, back: int) -> Window | None:
        """The window ending ``back`` smoothed samples before the newest one."""
        if self._count - back < self.n or len(self._sm) < self.n + back:
            return None
        L = len(self._sm)
        rows = [self._sm[i] for i in range(L - back - self.n, L - back)]
        arr = np.array(rows)
        feats = window_features(arr[:, 0], arr[:, 1], arr[:, 2], arr[:, 3])
        return Window(
            features=feats, s=float(arr[-1, 4]), t=self._t_pose, x=float(arr[-1, 0]), y=float(arr[-1, 1]),
            t_sample=float(arr[-1, 5]), ds=self.ds,
        )


def reconstruct_track(
    t: np.ndarray, x: np.ndarray, y: np.ndarray, reconstructor: PathReconstructor | None = None, all_windows: bool = False
) -> list[Window]:
    """Run a whole track through a (fresh) reconstructor; one window per pose that completed
    one (or every window with ``all_windows``)."""
    rec = reconstructor or PathReconstructor()
    rec.reset()
    out: list[Window] = []
    for ti, xi, yi in zip(t, x, y, strict=False):
        if all_windows:
            out.extend(rec.push_all(ti, xi, yi))
        else:
            w = rec.push(ti, xi, yi)
            if w is not None:
                out.append(w)
    return out
