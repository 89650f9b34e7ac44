import pytest

from shared.bus.keys import KeyError_, Keys


def test_key_shapes():
    k = Keys()
    assert k.steering == "humanav/walker1/steering"
    assert k.alive("controller") == "humanav/walker1/alive/controller"
    assert Keys("w2").pose == "humanav/w2/pose"
    assert Keys.service_from_alive(k.alive("motor-bridge")) == "motor-bridge"
    keys = k.all_data_keys()
    assert len(set(keys.values())) == len(keys)
    assert all(v.startswith("humanav/walker1/") for v in keys.values())


@pytest.mark.parametrize("bad", ["", "a/b", "*", "walker 1", "$x"])
def test_bad_ids_rejected(bad):
    with pytest.raises(KeyError_):
        Keys(bad)
    with pytest.raises(KeyError_):
        Keys().alive(bad)
