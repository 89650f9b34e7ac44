import pytest

from shared.bus.fuzzing import FAMILIES, example, is_rejected, payloads
from shared.bus.messages import ALL_MESSAGES


@pytest.mark.parametrize("model", ALL_MESSAGES, ids=lambda m: m.__name__)
def test_every_payload_is_rejected_and_every_family_appears(model):
    got = list(payloads(model, example(model), 60, seed=1))
    assert len(got) == 60
    assert {f for f, _ in got} >= set(FAMILIES) - {"value"}  # some models have no float field
    assert all(is_rejected(p, model) for _, p in got)


def test_a_valid_message_is_not_rejected():
    for model in ALL_MESSAGES:
        from shared.bus.messages import encode

        assert not is_rejected(encode(example(model)), model)
