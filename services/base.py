"""Common runner for every humanav process.

A service subclasses :class:`Service`, sets ``name`` (and ``tick_hz`` if it has periodic
work), declares its publishers/subscribers in :meth:`Service.setup` and does periodic
work in :meth:`Service.tick`. :func:`run_service` provides everything else: settings,
logging, the bus session (closed on any exit), the liveliness token
``humanav/<robot>/alive/<name>``, a heartbeat on ``heartbeat/<name>``, received /
dropped / rejected counters on ``status/<name>``, and a graceful stop on SIGINT/SIGTERM.
"""

from __future__ import annotations

import gc
import importlib
import logging
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any, ClassVar, TypeVar

from shared.bus.keys import Keys
from shared.bus.local import LocalBus
from shared.bus.messages import Heartbeat, ServiceStatus
from shared.bus.session import Bus, Counters, open_bus
from shared.settings import Settings, get_settings

LOG_FORMAT = "%(asctime)s %(levelname)-7s %(name)s: %(message)s"


def setup_logging(level: str | None = None) -> None:
    level = (level or os.environ.get("HUMANAV_LOG_LEVEL") or "INFO").upper()
    logging.basicConfig(level=level, format=LOG_FORMAT, stream=sys.stderr, force=True)


@dataclass
class ServiceContext:
    settings: Settings
    bus: Bus
    keys: Keys
    counters: Counters
    stop: threading.Event
    log: logging.Logger


class Service:
    """Base class of a humanav process (see module docstring)."""

    name: ClassVar[str] = "service"
    tick_hz: ClassVar[float | None] = None

    def __init__(self, ctx: ServiceContext) -> None:
        self.ctx = ctx
        self.settings = ctx.settings
        self.bus = ctx.bus
        self.keys = ctx.keys
        self.counters = ctx.counters
        self.log = ctx.log
        self.state = "running"

    def setup(self) -> None:
        """Declare publishers, subscribers and queryables."""

    def tick(self, now: float) -> None:
        """Periodic work at ``tick_hz`` (monotonic ``now``)."""

    def teardown(self) -> None:
        """Release resources (the bus closes by itself afterwards)."""

    def info(self) -> dict[str, str]:
        """Extra key/values for the status message."""
        return {}

    def period(self) -> float | None:
        hz = self.tick_hz
        return 1.0 / hz if hz else None


S = TypeVar("S", bound=Service)


def _bus_links(bus: Bus, mode: str) -> dict[str, str]:
    """``bus.mode`` and, in peer mode, ``bus.peers``: how many direct peer links the session has (status info)."""
    if mode != "peer":
        return {"bus.mode": mode}
    try:
        return {"bus.mode": mode, "bus.peers": str(len(list(bus.session.info.peers_zid())))}
    except Exception:  # noqa: BLE001 - a closing session: no count
        return {"bus.mode": mode}


def load_service_class(target: str) -> type[Service]:
    """``package.module:Class`` → the class."""
    mod_name, _, cls_name = target.partition(":")
    if not cls_name:
        raise ValueError(f"service target {target!r} must look like 'package.module:Class'")
    mod = importlib.import_module(mod_name)
    cls = getattr(mod, cls_name)
    if not (isinstance(cls, type) and issubclass(cls, Service)):
        raise TypeError(f"{target} is not a Service subclass")
    return cls


def in_process(cls: type[S], settings: Settings, *, robot_id: str = "walker1") -> tuple[S, LocalBus]:
    """``cls`` built and set up on a :class:`shared.bus.local.LocalBus` (no session, no main loop): its callbacks can
    be called directly and what it publishes is recorded (``humanav bench chain``, in-process tests)."""
    bus = LocalBus()
    ctx = ServiceContext(settings=settings, bus=bus, keys=Keys(robot_id), counters=Counters(),  # type: ignore[arg-type]
                         stop=threading.Event(), log=logging.getLogger(f"humanav.{cls.name}"))  # fmt: skip
    svc = cls(ctx)
    svc.setup()
    return svc, bus


def run_service(cls: type[Service], settings: Settings | None = None, *, name: str | None = None) -> int:
    """Run one service until SIGINT/SIGTERM. Returns the exit code."""
    settings = settings or get_settings()
    setup_logging()
    svc_name = name or cls.name
    log = logging.getLogger(f"humanav.{svc_name}")
    stop = threading.Event()

    def on_signal(signum: int, _frame: Any) -> None:
        log.info("received %s, stopping", signal.Signals(signum).name)
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)

    if settings.bus.realtime and svc_name in settings.bus.realtime_services:  # before the session: its threads inherit it
        from shared.common.realtime import realtime

        why = realtime()
        if why is not None:
            log.warning("bus.realtime: cannot run real-time (%s); on the default scheduler", why)
    keys = Keys(settings.bus.robot_id)
    counters = Counters()
    started = time.monotonic()
    try:
        wait_s = float(os.environ.get("HUMANAV_BUS_WAIT_S", "60"))
        with open_bus(settings.bus, keys=keys, counters=counters, wait_s=wait_s) as bus:
            ctx = ServiceContext(settings=settings, bus=bus, keys=keys, counters=counters, stop=stop, log=log)
            svc = cls(ctx)
            hb_pub = bus.publisher(keys.heartbeat(svc_name), Heartbeat)
            st_pub = bus.publisher(keys.status(svc_name), ServiceStatus)
            svc.setup()
            # what start-up loaded (maps, models, roadmaps) is never scanned by the collector again: a full
            # collection in the loop then walks only what the loop allocates, not the whole heap
            gc.collect()
            gc.freeze()
            bus.liveliness_token(keys.alive(svc_name))
            log.info("%s up (pid %d, robot %s)", svc_name, os.getpid(), keys.robot_id)
            hb_seq = 0
            hb_period = settings.bus.heartbeat_period_s
            st_period = settings.bus.status_period_s
            tick_period = svc.period()
            now = time.monotonic()
            next_hb = now
            next_st = now
            next_tick = now if tick_period else float("inf")
            pid = os.getpid()
            while not stop.is_set():
                now = time.monotonic()
                if now >= next_tick:
                    try:
                        svc.tick(now)
                    except Exception:  # noqa: BLE001 - a failing tick is counted, never fatal
                        counters.inc("errors.tick")
                        log.exception("tick failed")
                    next_tick += tick_period  # type: ignore[operator]
                    if next_tick < now:  # fell behind: skip, do not burst
                        counters.inc("overruns.tick")
                        next_tick = now + tick_period  # type: ignore[operator]
                if now >= next_hb:
                    hb_pub.put(Heartbeat(robot_id=keys.robot_id, service=svc_name, pid=pid, seq=hb_seq))
                    hb_seq += 1
                    next_hb = now + hb_period
                if now >= next_st:
                    links = _bus_links(bus, settings.bus.mode)
                    st_pub.put(
                        ServiceStatus(
                            robot_id=keys.robot_id,
                            service=svc_name,
                            state=svc.state,
                            uptime_s=now - started,
                            counters=counters.snapshot(),
                            info={**links, **{k: str(v)[:200] for k, v in svc.info().items()}},
                        )
                    )
                    next_st = now + st_period
                wait = min(next_tick, next_hb, next_st) - time.monotonic()
                if wait > 0:
                    stop.wait(wait)
            hb_pub.put(Heartbeat(robot_id=keys.robot_id, service=svc_name, pid=pid, seq=hb_seq, state="stopping"))
            try:
                svc.teardown()
            except Exception:  # noqa: BLE001
                log.exception("teardown failed")
    except Exception as exc:  # noqa: BLE001
        log.error("%s failed: %s", svc_name, exc)
        log.debug("details", exc_info=True)
        return 1
    log.info("%s stopped", svc_name)
    return 0
