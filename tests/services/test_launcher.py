"""services/launcher.py: the bus topology each started service gets (no processes started here)."""

from __future__ import annotations

import json

from services.launcher import Stack
from shared.bus.session import is_loopback_endpoint


def test_router_topology_makes_every_service_a_client():
    st = Stack(topology="router")
    assert st.topology_env("motor-bridge") == {} and st.topology_env("api") == {}
    assert st.env_for(st.topology_env("controller"))["HUMANAV_BUS__MODE"] == "client"


def test_peer_topology_gives_each_chain_service_its_own_loopback_port():
    st = Stack(topology="peer", peer_services=["motor-bridge", "controller"])
    mb, ctl = st.topology_env("motor-bridge"), st.topology_env("controller")
    assert mb["HUMANAV_BUS__MODE"] == ctl["HUMANAV_BUS__MODE"] == "peer"
    eps = [json.loads(e["HUMANAV_BUS__LISTEN"]) for e in (mb, ctl)]
    assert all(len(e) == 1 and is_loopback_endpoint(e[0]) for e in eps) and eps[0] != eps[1]
    assert st.topology_env("motor-bridge") == mb  # a restart listens on the same port
    assert st.peer_endpoints == {"motor-bridge": eps[0][0], "controller": eps[1][0]}
    env = st.env_for(st.topology_env("api"))  # not on the chain: a client of the router
    assert env["HUMANAV_BUS__MODE"] == "client" and json.loads(env["HUMANAV_BUS__CONNECT"]) == [st.endpoint]


def test_topology_defaults_to_the_bus_setting(monkeypatch):
    from shared.settings import get_settings

    monkeypatch.setenv("HUMANAV_BUS__TOPOLOGY", "peer")
    get_settings.cache_clear()
    try:
        assert Stack().topology == "peer"
    finally:
        monkeypatch.delenv("HUMANAV_BUS__TOPOLOGY")
        get_settings.cache_clear()
    assert Stack().topology == "router"
