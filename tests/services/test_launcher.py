"""services/launcher.py: the topology each service gets; stopping children while another thread starts and stops them."""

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


def test_close_while_another_thread_stops_and_starts_services_stops_everything(tmp_path):
    """A demo's run thread stops its services and starts new ones while the main thread closes the stack (SIGTERM):
    one it stopped first is gone without an error, one it starts after close is refused, nothing is left running.
    (The children were read without the lock: a KeyError out of close(), the demo ending with 1, not 143.)"""
    import os
    import sys

    import pytest

    from services.launcher import LaunchError

    st = Stack(topology="router")
    argv = [sys.executable, "-c", "import time\nwhile True: time.sleep(0.05)"]
    for n in ("a", "b"):
        st._spawn(n, argv, dict(os.environ))  # noqa: SLF001 - the launcher's own spawn
    procs = [c.proc for c in st.children.values()]
    terminate, refused = Stack._terminate, []

    def racing(c):  # the run thread, between two of close()'s steps: it stops "a" and starts "c"
        if c.name == "b" and not refused:
            st.stop("a")
            with pytest.raises(LaunchError, match="shutting down"):
                st._spawn("c", argv, dict(os.environ))  # noqa: SLF001
            refused.append("c")
        terminate(c)

    st._terminate = racing  # type: ignore[method-assign]
    codes = st.close(timeout=10)
    assert refused == ["c"] and "c" not in st.children and not st.children
    assert codes["b"] is not None and all(p.poll() is not None for p in procs)


def test_close_from_another_thread_while_a_service_is_starting_waits_for_its_log_reader(monkeypatch):
    """close() (the demo's main thread on SIGTERM) finding a child whose log reader was not started yet joined it:
    RuntimeError out of close(), the demo ending with 1, not 143. The other thread now waits for the start."""
    import os
    import sys
    import threading

    import services.launcher as launcher

    st = Stack(topology="router")
    errors: list[BaseException] = []
    closer: list[threading.Thread] = []

    def close() -> None:
        try:
            st.close(timeout=10)
        except BaseException as exc:  # noqa: BLE001 - the test reports it
            errors.append(exc)

    class Reader(threading.Thread):
        def start(self) -> None:  # the moment just before a reader starts: the other thread closes the stack
            if not closer:
                closer.append(threading.Thread(target=close))
                closer[0].start()
                closer[0].join(1.0)  # done at once before the fix; blocked on the stack's lock after it
            super().start()

    monkeypatch.setattr(launcher.threading, "Thread", Reader)
    child = st._spawn("svc", [sys.executable, "-c", "import time; time.sleep(30)"], dict(os.environ))  # noqa: SLF001
    closer[0].join(20)
    assert not errors, errors
    assert not closer[0].is_alive() and child.proc.poll() is not None and not st.children
