import json

import pytest

from shared.bus.session import BusError, config_endpoints, endpoint_host, is_loopback_endpoint, make_config
from shared.settings import REPO_ROOT, BusSettings


def test_default_config_is_client_to_loopback_router_without_multicast():
    cfg = make_config(BusSettings())
    assert json.loads(cfg.get_json("mode")) == "client"
    eps = config_endpoints(cfg)
    assert eps["connect"] == ["tcp/127.0.0.1:7447"]
    assert eps["listen"] == []
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False


def test_router_config_file_is_loopback_only():
    cfg = make_config(BusSettings(), mode="router", config_file=str(REPO_ROOT / "deploy/zenoh/router.json5"))
    eps = config_endpoints(cfg)
    assert eps["listen"] and all(is_loopback_endpoint(e) for e in eps["listen"])
    assert eps["connect"] == []
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False


@pytest.mark.parametrize(
    "ep, host, loop",
    [("tcp/127.0.0.1:7447", "127.0.0.1", True), ("tcp/[::1]:7447", "[::1]", True),
     ("tcp/localhost:1", "localhost", True), ("tcp/0.0.0.0:7447", "0.0.0.0", False),
     ("tcp/192.168.1.5:7447", "192.168.1.5", False)],
)  # fmt: skip
def test_endpoint_host(ep, host, loop):
    assert endpoint_host(ep) == host
    assert is_loopback_endpoint(ep) is loop


def test_missing_config_file_is_clear():
    with pytest.raises(BusError, match="not found"):
        make_config(BusSettings(), config_file="deploy/zenoh/nope.json5")
