"""Localiser accuracy in simulation on the povo2Atrium marker layout (goal: RMS ≤ 0.10 m).

Library level: the EKF of the localiser fed by the simulated walker's encoders and floor
camera; process level: the real motor bridge (sim driver) and localiser processes.
"""

import json
import math

import numpy as np
import pytest

from shared.bus.messages import PersonState, Pose
from shared.guidance.localisation import EKFParams, MarkerEKF
from shared.settings import load_settings
from shared.sim.scenario import make_world


def ekf_for(world, settings):
    markers = {m.id: (m.x, m.y, m.theta) for m in world.fmap.markers}
    loc = settings.localiser
    return MarkerEKF(EKFParams(rear_track_m=settings.walker.rear_track_m, odom_sigma_m=loc.odom_sigma_m,
                               odom_sigma_rad=loc.odom_sigma_rad, gate_chi2=loc.gate_chi2), markers)  # fmt: skip


@pytest.mark.parametrize("profile", ["diligent", "rough"])
@pytest.mark.parametrize("known_start", [True, False])
def test_ekf_accuracy_in_sim_povo2atrium(profile, known_start):
    s = load_settings()
    world = make_world(profile, "povo2Atrium", settings=s)
    ekf = ekf_for(world, s)
    if known_start:
        st = world.state
        ekf.init(st.x, st.y, st.theta, sigma=0.02)
    errs = []
    for _ in range(4000):
        r = world.step(0.01, 0.0, 0.0)
        ekf.predict(r.walker.d_left_m, r.walker.d_right_m)
        for m in r.sightings:
            ekf.update_marker(m.marker_id, m.dx_m, m.dy_m, m.dtheta_rad, m.sigma_m, m.sigma_rad)
        if ekf.initialised:
            errs.append(math.hypot(ekf.pose[0] - world.state.x, ekf.pose[1] - world.state.y))
        if world.person.arrived:
            break
    assert world.camera.seen > 20 and ekf.accepted > 20
    assert len(errs) > 1000
    rms = float(np.sqrt(np.mean(np.square(errs))))
    assert rms <= 0.10, rms


@pytest.mark.integration
@pytest.mark.slow
def test_localiser_process_accuracy_with_sim_driver(harness):
    scenario = {"map": "povo2Atrium", "start": [-4.0, 1.1, 0.0], "goal": "east_bay", "profile": "diligent"}
    env = {"HUMANAV_MAPS__ACTIVE": "povo2Atrium", "HUMANAV_MOTOR__DRIVER": "sim",
           "HUMANAV_SIM__SCENARIO": json.dumps(scenario), "HUMANAV_LOCALISER__INITIAL_POSE": "[-4.0, 1.1, 0.0]"}  # fmt: skip
    truth = harness.collect(harness.keys.sim_person, PersonState)
    poses = harness.collect(harness.keys.pose, Pose)
    harness.start("localiser", "motor-bridge", env=env)
    poses.wait_for(lambda p: p.x_m > 2.0, timeout=30)  # ~7 m of walking past the markers
    by_seq = {m.seq: m for m in truth.messages}
    errs = [math.hypot(p.x_m - by_seq[p.odom_seq].x_m, p.y_m - by_seq[p.odom_seq].y_m)
            for p in poses.messages if p.odom_seq in by_seq]  # fmt: skip
    assert len(errs) > 500
    st = harness.status("localiser", pred=lambda s: int(s.info.get("markers_accepted", "0")) > 5, timeout=5)
    assert int(st.info["markers_accepted"]) > 5
    assert float(np.sqrt(np.mean(np.square(errs)))) <= 0.10
