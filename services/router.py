"""The Zenoh router process (``humanav router``): mode router, config from ``deploy/zenoh/router.json5``
(or the file given), its own liveliness token ``humanav/<robot>/alive/router``; stops on SIGINT/SIGTERM."""

from __future__ import annotations

import os
import signal
import sys
import threading

from shared.settings import REPO_ROOT

DEFAULT_CONFIG = REPO_ROOT / "deploy" / "zenoh" / "router.json5"
#: the router's liveliness token is ``alive/<TOKEN_NAME>``; it publishes no heartbeat (``humanav health router``
#: checks the token alone: the router container's healthcheck in deploy/compose.local.yaml)
TOKEN_NAME = "router"


def run_router(config: str | None = None, listen: list[str] | None = None, *, realtime: bool = False) -> int:
    """Run the router until SIGINT/SIGTERM. ``listen`` overrides the file's endpoints (default: the
    comma-separated ``HUMANAV_ROUTER_LISTEN``, else the file's). ``realtime`` (or ``bus.realtime``): SCHED_FIFO
    before the session opens (its threads inherit it); without the privilege it says so and runs on. Raises
    shared.bus.session.BusError."""
    from services.base import setup_logging
    from shared.bus.keys import Keys
    from shared.bus.session import make_config, open_session
    from shared.settings import get_settings

    setup_logging()
    settings = get_settings()
    # an installed (non-editable) package has no deploy/ directory: the file's settings, built in
    builtin = not config and not DEFAULT_CONFIG.is_file()
    config = config or ("" if builtin else str(DEFAULT_CONFIG))
    if listen is None and os.environ.get("HUMANAV_ROUTER_LISTEN"):
        listen = [e for e in os.environ["HUMANAV_ROUTER_LISTEN"].split(",") if e]
    if builtin and not listen:
        listen = ["tcp/127.0.0.1:7447"]
    cfg = make_config(settings.bus, mode="router", config_file=config, listen=listen)
    if builtin:
        cfg.insert_json5("scouting/gossip/enabled", "true")
        cfg.insert_json5("timestamping/enabled", '{"router": true, "peer": true, "client": false}')
    if realtime or settings.bus.realtime:
        from shared.common.realtime import realtime as make_realtime

        why = make_realtime()
        if why is not None:
            print(f"router: cannot run real-time ({why}); on the default scheduler", file=sys.stderr, flush=True)
    session = open_session(cfg)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    keys = Keys(settings.bus.robot_id)
    try:
        tok = session.liveliness().declare_token(keys.alive(TOKEN_NAME))
        print(f"router up (pid {os.getpid()}), config {config or '(built in)'}, listen {listen or 'from file'}",
              file=sys.stderr, flush=True)
        while not stop.is_set():
            stop.wait(0.5)
        tok.undeclare()
    finally:
        session.close()
    return 0
