"""Who is up on the bus: live services from their liveliness tokens and heartbeats (``humanav ps``), and
one service's health (``humanav health``, the containers' healthcheck)."""

from __future__ import annotations

import threading
import time
from typing import Any


def live_services(timeout: float = 1.0) -> dict[str, dict[str, Any]]:
    """name → {"alive": True, "heartbeat_age_s": float|None, "pid": int|None}. Raises BusError."""
    from shared.bus.messages import Heartbeat
    from shared.bus.session import open_bus

    with open_bus(wait_s=timeout) as bus:
        hb: dict[str, Heartbeat] = {}
        got_at: dict[str, float] = {}

        def on_hb(m: Heartbeat) -> None:
            hb[m.service] = m
            got_at[m.service] = time.time()

        bus.subscribe(bus.keys.heartbeat_all, Heartbeat, on_hb)
        names = [bus.keys.service_from_alive(k) for k in bus.alive(timeout=timeout)]
        time.sleep(min(0.3, timeout))
        out: dict[str, dict[str, Any]] = {}
        for n in names:
            m = hb.get(n)
            out[n] = {
                "alive": True,
                "pid": m.pid if m else None,
                "heartbeat_age_s": round(time.time() - got_at[n], 3) if m else None,
            }
        return out


def service_health(service: str, timeout: float = 2.0) -> tuple[bool, bool]:
    """(liveliness token present, a fresh heartbeat not ``stopping`` within 4 × ``bus.heartbeat_timeout_s``
    (≥ 0.5 s)). ``router`` (``humanav router``, which publishes no heartbeat): (token, token). Raises BusError
    when the bus cannot be reached."""
    from services.router import TOKEN_NAME
    from shared.bus.messages import Heartbeat
    from shared.bus.session import open_bus
    from shared.settings import get_settings

    fresh = get_settings().bus.heartbeat_timeout_s
    with open_bus(wait_s=timeout) as bus:
        if service == TOKEN_NAME:
            alive = bool(bus.alive(bus.keys.alive(service), timeout=timeout))
            return alive, alive
        got = threading.Event()

        def on_hb(m: Heartbeat) -> None:
            if m.service == service and m.state != "stopping":
                got.set()

        bus.subscribe(bus.keys.heartbeat(service), Heartbeat, on_hb)
        alive = bool(bus.alive(bus.keys.alive(service), timeout=timeout))
        beat = got.wait(max(fresh * 4, 0.5))
    return alive, beat
