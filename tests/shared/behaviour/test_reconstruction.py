"""Live path reconstruction: κ and θ from noisy poses, thinning, bounded memory, restarts."""

from __future__ import annotations

import numpy as np
import pytest

from shared.behaviour.dataset import clothoid_path
from shared.behaviour.reconstruction import PathReconstructor, ReconstructionError, reconstruct_track

TRUE = clothoid_path(
    [(3.0, 0.0, 0.0), (2.0, 0.0, 0.8), (2.0, 0.8, 0.8), (2.0, 0.8, -0.5), (3.0, -0.5, -0.5), (2.0, -0.5, 0.0), (3.0, 0.0, 0.0)],
    ds=0.005,
)


def _poses(hz: float, speed: float, sigma: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    s = np.arange(0.0, TRUE.s[-1], speed / hz)
    idx = np.round(s / 0.005).astype(int)
    return s / speed, TRUE.x[idx] + rng.normal(0, sigma, len(idx)), TRUE.y[idx] + rng.normal(0, sigma, len(idx))


def _errors(windows) -> tuple[np.ndarray, np.ndarray]:
    """κ and θ errors of every window's last sample against the nearest point of the true path."""
    xy = np.column_stack([TRUE.x, TRUE.y])
    ek, et = [], []
    for w in windows:
        j = int(np.argmin(np.hypot(xy[:, 0] - w.x, xy[:, 1] - w.y)))
        ek.append(w.features[4, -1] - TRUE.kappa[j])
        th = np.arctan2(w.features[3, -1], w.features[2, -1])
        et.append(np.angle(np.exp(1j * (th - TRUE.theta[j]))))
    return np.array(ek), np.array(et)


def test_noiseless_clothoid_is_recovered() -> None:
    ws = reconstruct_track(*_poses(10, 1.0, 0.0), PathReconstructor(), all_windows=True)
    assert len(ws) > 100
    ek, et = _errors(ws)
    assert np.sqrt(np.mean(ek**2)) < 0.02 and np.abs(ek).max() < 0.1  # smoothing blurs κ-slope kinks
    assert np.abs(et).max() < 0.01


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_noisy_10hz_clothoid_kappa_within_tolerance(seed: int) -> None:
    ws = reconstruct_track(*_poses(10, 1.0, 0.005, seed), PathReconstructor(), all_windows=True)
    ek, et = _errors(ws)
    assert np.sqrt(np.mean(ek**2)) < 0.06, np.sqrt(np.mean(ek**2))
    assert abs(ek.mean()) < 0.02
    assert np.sqrt(np.mean(et**2)) < 0.03
    # turns are kept: the 0.8 m⁻¹ arc is seen as a strong left turn, the −0.5 arc as a right turn
    k = np.array([w.features[4, -1] for w in ws])
    assert k.max() > 0.65 and k.min() < -0.4


def test_low_rate_2_5hz_gives_windows() -> None:
    rec = PathReconstructor()
    t, x, y = _poses(2.5, 1.2, 0.01)
    per_pose = [len(rec.push_all(*p)) for p in zip(t, x, y, strict=False)]
    assert max(per_pose) >= 4  # 0.48 m per pose → several samples, hence several windows
    ek, _ = _errors(reconstruct_track(t, x, y, PathReconstructor()))
    assert np.sqrt(np.mean(ek**2)) < 0.2


def test_window_format_and_first_window_delay() -> None:
    rec = PathReconstructor(n=12, ds=0.1, smooth_span=1.0)
    first = None
    for t, x, y in zip(*_poses(10, 1.0, 0.0), strict=False):
        w = rec.push(t, x, y)
        if w is not None:
            first = w
            break
    assert first is not None
    assert first.features.shape == (5, 12) and first.features.dtype == np.float32
    assert first.features[0, 0] == 0 and first.features[1, 0] == 0
    # the last sample needs half a span of path after it: 11 + 5 samples of 0.1 m
    assert first.s == pytest.approx(1.6, abs=1e-6)
    assert first.start_s == pytest.approx(0.5, abs=1e-6)
    assert first.t >= first.t_sample
    np.testing.assert_allclose(np.hypot(*np.diff(first.features[:2], axis=1)), 0.1, atol=2e-3)


def test_close_points_dropped_and_memory_bounded() -> None:
    rec = PathReconstructor()
    for i in range(20000):  # 100 Hz at 0.5 m/s along x: 5 mm steps
        rec.push(i * 0.01, i * 0.005, 0.0)
    assert rec.kept <= 20000 * 0.005 / 0.05 + 2
    assert len(rec._rx) <= rec.span_len and len(rec._sm) <= rec.n + 25
    w = rec.latest()
    assert w is not None and abs(w.features[4]).max() < 1e-6


def test_jump_and_silent_move_restart_the_path_but_a_pause_does_not() -> None:
    rec = PathReconstructor()
    for i in range(40):
        rec.push(i * 0.1, i * 0.1, 0.0)
    assert rec.latest() is not None
    assert rec.push(4.0, 50.0, 0.0) is None  # 46 m jump
    assert rec.resets == 1 and rec.latest() is None
    for i in range(40):
        rec.push(5 + i * 0.1, 50 + i * 0.1, 0.0)
    before = rec.latest()
    rec.push(100.0, 54.0, 0.0)  # a long pause in place keeps the path (a person who stops and goes on)
    assert rec.resets == 1 and rec.latest() is not None and rec.latest().s > before.s  # continued
    rec.push(200.0, 55.2, 0.0)  # a long silence after which the walker is elsewhere: restart
    assert rec.resets == 2
    rec.reset()
    assert rec.latest() is None and rec.arc_length == 0


def test_bad_input() -> None:
    rec = PathReconstructor()
    with pytest.raises(ReconstructionError):
        rec.push(0.0, float("nan"), 0.0)
    with pytest.raises(ReconstructionError):
        PathReconstructor(smooth_span=0.2, smooth_order=3)
    rec.push(1.0, 0.0, 0.0)
    assert rec.push(0.5, 1.0, 0.0) is None  # out of order: ignored
