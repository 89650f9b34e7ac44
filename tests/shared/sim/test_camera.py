"""Floor marker camera: range, field of view, dropouts, noise, frame rate; consistent with the EKF's model."""

import math

import numpy as np
import pytest

from shared.guidance.localisation import EKFParams, MarkerEKF
from shared.maps.model import Marker
from shared.sim.camera import CameraParams, FloorCamera

EXACT = CameraParams(range_m=1.0, fov_rad=1.2, dropout=0.0, sigma_m=0.0, sigma_rad=0.0, rate_hz=10.0, offset_m=0.35)


def test_range_and_field_of_view():
    ms = [Marker(1, 1.0, 0.0, 0.0), Marker(2, 2.0, 0.0, 0.0), Marker(3, 0.35, 0.8, 0.0), Marker(4, -0.5, 0.0, 0.0),
          Marker(5, 0.35 + 0.7 * math.cos(0.5), 0.7 * math.sin(0.5), 0.0)]  # fmt: skip
    cam = FloorCamera(ms, EXACT)
    seen = {int(cam.ids[i]) for i in cam.visible(0.0, 0.0, 0.0)}
    assert seen == {1, 5}  # 2 too far, 3 outside the ±0.6 rad view, 4 behind
    assert {int(cam.ids[i]) for i in cam.visible(0.0, 0.0, math.pi)} == {4}  # turned around


def test_exact_observation_inverts_to_the_true_pose():
    m = Marker(7, 3.0, 2.0, 0.4)
    cam = FloorCamera([m], EXACT)
    x, y, th = 2.4, 1.7, 0.3
    (s,) = cam.observe(x, y, th)
    ekf = MarkerEKF(EKFParams(), {7: (m.x, m.y, m.theta)})
    ekf.update_marker(s.marker_id, s.dx_m, s.dy_m, s.dtheta_rad, s.sigma_m, s.sigma_rad)  # initialises from it
    assert ekf.pose == pytest.approx((x, y, th), abs=1e-9)


def test_dropout_and_noise_statistics():
    m = Marker(1, 0.9, 0.0, 0.0)
    p = CameraParams(range_m=1.0, fov_rad=1.2, dropout=0.3, sigma_m=0.02, sigma_rad=0.01, rate_hz=10.0, offset_m=0.35)
    cam = FloorCamera([m], p, seed=1)
    obs = [cam.observe(0.0, 0.0, 0.0) for _ in range(4000)]
    hits = [o[0] for o in obs if o]
    assert len(hits) / len(obs) == pytest.approx(0.7, abs=0.03)
    dx = np.array([h.dx_m for h in hits])
    assert dx.mean() == pytest.approx(0.9, abs=0.003) and dx.std() == pytest.approx(0.02, rel=0.1)
    assert FloorCamera([m], CameraParams(dropout=1.0)).observe(0.0, 0.0, 0.0) == []


def test_frame_rate():
    cam = FloorCamera([Marker(1, 0.9, 0.0, 0.0)], EXACT)
    frames = sum(bool(cam.step(0.01, 0.0, 0.0, 0.0)) for _ in range(200))
    assert frames == 20  # 10 Hz over 2 s
