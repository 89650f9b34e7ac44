"""Reconstructor and classifier services in isolation (real processes through the harness)."""

import math
import time

import numpy as np
import pytest

from shared.bus.messages import (
    ClassifyReply,
    ClassifyRequest,
    Confidence,
    PathWindow,
    Pose,
    decode,
    encode,
)
from tests.factories import corridor_mission as straight_mission
from tests.factories import wait_subscribed

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def arc_poses(radius, length=6.0, v=0.6, hz=20.0, x0=2.0, y0=2.0):
    """Poses along a straight lead-in then a circular arc (left if radius > 0), at hz."""
    out = []
    n = int(length / v * hz)
    for i in range(n):
        s = i * v / hz
        if s < 2.0:
            out.append((x0 + s, y0, 0.0))
        else:
            a = (s - 2.0) / radius
            out.append((x0 + 2.0 + radius * math.sin(a), y0 + radius * (1 - math.cos(a)), a))
    return out


def test_reconstructor_windows_and_reset_on_mission_and_jump(harness):
    harness.start("reconstructor")
    wins = harness.collect(harness.keys.window, PathWindow)
    wait_subscribed(harness, harness.keys.pose, harness.keys.mission)
    for i, (x, y, th) in enumerate(arc_poses(3.0)):
        harness.publish(harness.keys.pose, Pose(seq=i, x_m=x, y_m=y, theta_rad=th, odom_seq=i))
        time.sleep(0.005)
    w = wins.wait_for(lambda m: m.s_m > 3.0, timeout=5)
    assert w.n == 12 and len(w.features) == 60
    feats = np.array(w.features).reshape(5, 12)
    assert np.allclose(feats[2] ** 2 + feats[3] ** 2, 1.0, atol=1e-4)
    harness.publish(harness.keys.mission, straight_mission("new"))
    st = harness.status("reconstructor", pred=lambda s: s.counters.get("resets.mission", 0) >= 1)
    assert st.counters["resets.mission"] == 1
    harness.publish(harness.keys.pose, Pose(seq=999, x_m=1.0, y_m=1.0, theta_rad=0.0))
    harness.publish(harness.keys.pose, Pose(seq=1000, x_m=15.0, y_m=15.0, theta_rad=0.0))
    harness.status("reconstructor", pred=lambda s: s.counters.get("resets.jump", 0) >= 1)


def test_classifier_service_live_and_batch(harness):
    harness.start("reconstructor", "classifier")
    confs = harness.collect(harness.keys.confidence, Confidence)
    wait_subscribed(harness, harness.keys.pose)
    for i, (x, y, th) in enumerate(arc_poses(2.5, length=5.5)):
        harness.publish(harness.keys.pose, Pose(seq=i, x_m=x, y_m=y, theta_rad=th, odom_seq=i))
        time.sleep(0.005)
    c = confs.wait_for(lambda m: m.s_m > 4.5, timeout=10)
    assert c.p_left > 0.5, c
    assert len(c.latent) == 5
    # the batch queryable
    left = np.zeros((5, 12), np.float32)
    s = np.arange(12) * 0.1
    a = s / 2.0
    left[0], left[1], left[2], left[3], left[4] = 2.0 * np.sin(a), 2.0 * (1 - np.cos(a)), np.cos(a), np.sin(a), 0.5
    req = ClassifyRequest(n=12, windows=[left.reshape(-1).tolist(), left.reshape(-1).tolist()])
    replies = [decode(b, ClassifyReply) for b in harness.query(harness.keys.classify, encode(req))]
    assert replies and replies[0].error is None and len(replies[0].probabilities) == 2
    assert np.argmax(replies[0].probabilities[0]) == 0
    bad = [decode(b, ClassifyReply) for b in harness.query(harness.keys.classify, b"\xc1junk")]
    assert bad and bad[0].error
    assert harness.child("classifier").alive()
