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


def test_stop_all_signals_each_service_once_so_a_graceful_shutdown_ends_with_0(tmp_path):
    """Services whose SIGTERM handler hands the signal back to the default while they shut down (as a service does
    once its loop has ended): a second SIGTERM, sent while the launcher waited for another service, would kill one
    mid-shutdown (−15)."""
    import os
    import sys
    import time

    from services.harness import wait_until

    def child(name: str, shutdown_s: float) -> list[str]:
        code = (
            "import signal, sys, time, pathlib\n"
            "def bye(*_):\n"
            "    signal.signal(signal.SIGTERM, signal.SIG_DFL)\n"
            f"    time.sleep({shutdown_s})\n"
            "    sys.exit(0)\n"
            "signal.signal(signal.SIGTERM, bye)\n"
            f"pathlib.Path({str(tmp_path / name)!r}).touch()\n"
            "while True: time.sleep(0.05)\n"
        )
        return [sys.executable, "-c", code]

    st = Stack(topology="router")
    # stopped in reverse order: "late" is waited for after "first", and is still shutting down by then
    st._spawn("late", child("late", 1.5), dict(os.environ))  # noqa: SLF001 - the launcher's own spawn
    st._spawn("first", child("first", 0.5), dict(os.environ))  # noqa: SLF001
    wait_until(lambda: (tmp_path / "late").exists() and (tmp_path / "first").exists(), timeout=20)
    t0 = time.monotonic()
    assert st.stop_all(timeout=10) == {"first": 0, "late": 0}
    assert time.monotonic() - t0 >= 1.4  # each shut down through its handler
