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


def _localiser(delay_s: float):  # type: ignore[no-untyped-def]
    from services.base import in_process
    from services.localiser import Localiser
    from shared.settings import Settings

    s = Settings(maps={"active": "cross"}, localiser={"initial_pose": [0.0, 0.0, 0.0], "public_pose_delay_s": delay_s})
    return in_process(Localiser, s)


def test_each_pose_goes_to_the_controller_first_and_to_everyone_its_delay_later():
    import time

    from shared.bus.messages import Odometry
    from tests.factories import wait_until

    loc, bus = _localiser(0.05)
    k = loc.keys
    try:
        t0 = time.monotonic()
        bus.deliver(k.odometry, Odometry(seq=0, dt_s=0.01, d_left_m=0.01, d_right_m=0.01, ticks_left=0, ticks_right=0))
        assert bus.keys_out() == [k.control_pose]  # the controller's copy at once, on the callback's thread
        assert wait_until(lambda: len(bus.out) == 2, timeout=5)
        assert time.monotonic() - t0 >= 0.05
        (k1, first), (k2, second) = bus.out
        assert (k1, k2) == (k.control_pose, k.pose) and first is second and first.odom_seq == 0
    finally:
        loc.teardown()


def test_no_delay_sends_both_copies_at_once_the_controllers_first():
    from shared.bus.messages import Odometry

    loc, bus = _localiser(0.0)
    k = loc.keys
    try:
        for seq in range(3):
            bus.deliver(k.odometry, Odometry(seq=seq, dt_s=0.01, d_left_m=0.01, d_right_m=0.01, ticks_left=seq,
                                             ticks_right=seq))  # fmt: skip
        assert bus.keys_out() == [k.control_pose, k.pose] * 3
    finally:
        loc.teardown()
