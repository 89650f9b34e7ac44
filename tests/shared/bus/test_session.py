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


def test_peer_mode_gossips_through_the_router_and_checks_openers_against_the_peer_dictionary(tmp_path):
    users = tmp_path / "peer-users.txt"
    users.write_text("controller:pw\n")
    bus = BusSettings(mode="peer", listen=["tcp/127.0.0.1:7450"], user="controller", password="pw",
                      peer_users_file=str(users))  # fmt: skip
    cfg = make_config(bus)
    assert json.loads(cfg.get_json("mode")) == "peer"
    assert config_endpoints(cfg) == {"listen": ["tcp/127.0.0.1:7450"], "connect": ["tcp/127.0.0.1:7447"]}
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False
    assert json.loads(cfg.get_json("scouting/gossip/enabled")) is True
    assert json.loads(cfg.get_json("transport/auth/usrpwd/dictionary_file")) == str(users)
    assert json.loads(cfg.get_json("connect/exit_on_failure"))["peer"] is False  # the router may come up later
    # a client never gets the peer dictionary (nobody opens links to it); a missing file is a clear error
    client = make_config(BusSettings(peer_users_file=str(users)))
    assert json.loads(client.get_json("transport/auth/usrpwd/dictionary_file")) is None
    with pytest.raises(BusError, match="not found"):
        make_config(BusSettings(mode="peer", peer_users_file=str(tmp_path / "nope.txt")))
    with pytest.raises(BusError, match="peer_users_file"):  # a user without a dictionary would link to no peer
        make_config(BusSettings(mode="peer", user="controller", password="pw"))


def test_router_topology_is_the_default():
    assert BusSettings().topology == "router"
    assert BusSettings().peer_services == ["motor-bridge", "localiser", "controller"]
