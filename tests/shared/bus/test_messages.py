import math

import msgpack
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shared.bus import messages as M
from shared.bus.fuzzing import example
from shared.bus.messages import ALL_MESSAGES, DecodeError, decode, encode

sample = example


@pytest.mark.parametrize("model", ALL_MESSAGES, ids=lambda m: m.__name__)
def test_round_trip(model):
    m = sample(model)
    b = encode(m)
    assert isinstance(msgpack.unpackb(b), dict)
    assert decode(b, model) == m


@pytest.mark.parametrize("model", ALL_MESSAGES, ids=lambda m: m.__name__)
def test_models_are_frozen(model):
    m = sample(model)
    from pydantic import ValidationError

    with pytest.raises(ValidationError, match="frozen"):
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


FIELDS = ["schema", "seq", "torque_left_nm", "features", "n", "cells", "robot_id", "x"]


@settings(max_examples=300, suppress_health_check=[HealthCheck.too_slow])
@given(st.dictionaries(st.sampled_from(FIELDS), msgpack_values))
def test_wrong_shape_maps_only_raise_decode_error(d):
    payload = msgpack.packb(d)
    for model in ALL_MESSAGES:
        try:
            decode(payload, model)
        except DecodeError:
            pass


def test_payload_cap_and_goal_tolerance_come_from_the_settings():
    from shared.settings import BusSettings, ControllerSettings

    assert M.DEFAULT_MAX_BYTES == BusSettings().max_payload_bytes == 1_048_576
    assert M.Message.MAX_BYTES == M.DEFAULT_MAX_BYTES and M.Mission.MAX_BYTES == 8 * M.DEFAULT_MAX_BYTES
    assert M.Mission.model_fields["goal_tolerance_m"].default == ControllerSettings().goal_tolerance_m == 0.5
