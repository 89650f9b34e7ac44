import math

import msgpack
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shared import messages as M
from shared.messages import ALL_MESSAGES, DecodeError, decode, encode


def sample(model: type[M.Message]) -> M.Message:
    """A valid instance of every message model."""
    cell = M.CellReference(ix=1, iy=2, cls="left", theta_rad=0.5, kappa_1pm=0.2, z=[0.1] * 5, support=0.7)
    kw: dict[type, dict] = {
        M.Heartbeat: dict(service="controller", pid=12, seq=3),
        M.ServiceStatus: dict(service="controller", state="running", uptime_s=1.5, counters={"received.pose": 3}),
        M.Odometry: dict(seq=1, dt_s=0.01, d_left_m=0.005, d_right_m=0.006, ticks_left=3, ticks_right=4),
        M.WheelState: dict(seq=1, alpha_left_rad=0.1, alpha_right_rad=0.09, effort_left_nm=0.5),
        M.MotorState: dict(seq=1, state="ok", driver="sim", applied_left_nm=1.0, applied_right_nm=-1.0),
        M.MarkerObservation: dict(marker_id=21, dx_m=0.3, dy_m=-0.1, dtheta_rad=0.2),
        M.Pose: dict(seq=1, x_m=1.0, y_m=2.0, theta_rad=0.3, v_mps=0.5),
        M.PathWindow: dict(seq=1, n=12, features=[0.0] * 60, s_m=3.0, t_s=1.0, x_m=1.0, y_m=2.0),
        M.Confidence: dict(seq=1, p_left=0.2, p_right=0.3, p_straight=0.5, latent=[0.0] * 5),
        M.ClassifyRequest: dict(n=12, windows=[[0.0] * 60, [1.0] * 60]),
        M.ClassifyReply: dict(probabilities=[[0.2, 0.3, 0.5]], latents=[[0.0] * 5]),
        M.Mission: dict(mission_id="m1", map_hash="abc", goal_x_m=1.0, goal_y_m=2.0, cell_m=1.0, origin_x_m=0.0,
                        origin_y_m=0.0, route_x_m=[0.0, 1.0], route_y_m=[0.0, 1.0], cells=[cell]),
        M.MissionCancel: dict(mission_id="m1"),
        M.DynamicObstacle: dict(obstacle_id="o1", x_m=1.0, y_m=1.0, radius_m=0.4),
        M.SteeringCommand: dict(seq=1, torque_left_nm=1.5, torque_right_nm=-0.5, mode="guiding"),
        M.ControllerDiagnostics: dict(seq=1, mode="guiding", ref_class="left", **{"lambda": 0.3}),
        M.PersonState: dict(seq=1, profile="diligent", x_m=1.0, y_m=1.0, theta_rad=0.0, speed_mps=0.6),
        M.SimEvent: dict(kind="collision", detail="wall"),
    }
    return model(**kw[model])


@pytest.mark.parametrize("model", ALL_MESSAGES, ids=lambda m: m.__name__)
def test_round_trip(model):
    m = sample(model)
    b = encode(m)
    assert isinstance(msgpack.unpackb(b), dict)
    assert decode(b, model) == m


@pytest.mark.parametrize("model", ALL_MESSAGES, ids=lambda m: m.__name__)
def test_models_are_frozen(model):
    m = sample(model)
    with pytest.raises(Exception):
        m.robot_id = "x"  # type: ignore[misc]


def _bad(model, **changes):
    d = msgpack.unpackb(encode(sample(model)))
    d.update(changes)
    return msgpack.packb(d)


@pytest.mark.parametrize(
    "payload, reason",
    [
        (b"", "empty"),
        (b"\xc1", "malformed msgpack"),
        (msgpack.packb([1, 2, 3]), "expected a msgpack map"),
        (_bad(M.SteeringCommand, schema=99), "unknown schema version"),
        (_bad(M.SteeringCommand, torque_left_nm=math.nan), "finite"),
        (_bad(M.SteeringCommand, torque_left_nm=math.inf), "finite"),
        (_bad(M.SteeringCommand, torque_left_nm="1.0"), "valid number"),
        (_bad(M.SteeringCommand, mode="turbo"), "mode"),
        (_bad(M.SteeringCommand, extra=1), "extra"),
        (msgpack.packb({"schema": 1, "seq": 1}), "torque_left_nm"),
        (_bad(M.SteeringCommand, torque_left_nm=1e6), "less than or equal"),
        (b"\x00" * (M.DEFAULT_MAX_BYTES + 1), "exceeds"),
    ],
)
def test_decode_errors(payload, reason):
    with pytest.raises(DecodeError) as ei:
        decode(payload, M.SteeringCommand)
    assert reason in str(ei.value)


def test_path_window_shape_checked():
    with pytest.raises(DecodeError, match="5×n"):
        decode(_bad(M.PathWindow, features=[0.0] * 59), M.PathWindow)


def test_confidence_must_sum_to_one():
    with pytest.raises(DecodeError, match="sum"):
        decode(_bad(M.Confidence, p_left=0.9), M.Confidence)


@settings(max_examples=300, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=512))
def test_garbage_bytes_only_raise_decode_error(data):
    for model in (M.SteeringCommand, M.Pose, M.Mission, M.PathWindow):
        try:
            decode(data, model)
        except DecodeError:
            pass


msgpack_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats() | st.text(max_size=8) | st.binary(max_size=8),
    lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=8), c, max_size=4),
    max_leaves=20,
)


@settings(max_examples=300, suppress_health_check=[HealthCheck.too_slow])
@given(st.dictionaries(st.sampled_from(["schema", "seq", "torque_left_nm", "features", "n", "cells", "robot_id", "x"]), msgpack_values))
def test_wrong_shape_maps_only_raise_decode_error(d):
    payload = msgpack.packb(d)
    for model in ALL_MESSAGES:
        try:
            decode(payload, model)
        except DecodeError:
            pass
