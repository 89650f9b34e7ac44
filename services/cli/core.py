"""Core commands: run, router, up, ps, health, settings."""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading
import time
from typing import Any

from services.cli import CLIError


def register(sub: argparse._SubParsersAction) -> None:
    from services.registry import SERVICES

    p = sub.add_parser("run", help="run one service process (humanav run <service>)")
    p.add_argument("service", help="one of: " + ", ".join(s.name for s in SERVICES))
    p.add_argument("--target", help=argparse.SUPPRESS)  # package.module:Class (tests, plug-ins)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("router", help="run a Zenoh router (mode router) from deploy/zenoh/router.json5")
    p.add_argument("--config", default=None, help="json5 router config (default deploy/zenoh/router.json5)")
    p.add_argument("--listen", action="append", default=None, help="listen endpoint (repeatable); overrides the file")
    p.set_defaults(func=cmd_router)

    p = sub.add_parser("up", help="start the router and every service, stream their logs, stop on Ctrl-C")
    p.add_argument("--services", default=None, help="comma-separated subset (default: every service that exists)")
    p.add_argument("--port", type=int, default=7447, help="router port on 127.0.0.1 (default 7447)")
    p.add_argument("--timeout", type=float, default=60.0, help="seconds to wait for each service to be alive")
    p.add_argument("--for", dest="duration", type=float, default=None, help="stop after this many seconds")
    p.set_defaults(func=cmd_up)

    p = sub.add_parser("ps", help="list live services (from liveliness tokens)")
    p.add_argument("--json", action="store_true")
    p.add_argument("--timeout", type=float, default=1.0)
    p.set_defaults(func=cmd_ps)

    p = sub.add_parser("health", help="exit 0 when a service is alive and its heartbeat is fresh")
    p.add_argument("service")
    p.add_argument("--timeout", type=float, default=2.0)
    p.set_defaults(func=cmd_health)

    p = sub.add_parser("settings", help="show the effective settings")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--markdown", action="store_true", help="the README parameter table")
    g.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_settings)


# ---------------------------------------------------------------------- run
def cmd_run(args: argparse.Namespace) -> int:
    from services import registry
    from services.base import load_service_class, run_service
    from shared.settings import SettingsError, get_settings

    try:
        settings = get_settings()
    except SettingsError as exc:
        raise CLIError(str(exc)) from exc
    if args.target:
        target = args.target
    else:
        try:
            spec = registry.get(args.service)
        except registry.UnknownService as exc:
            raise CLIError(str(exc)) from exc
        target = spec.target
    cls = load_service_class(target)
    return run_service(cls, settings, name=args.service)


# ---------------------------------------------------------------------- router
def cmd_router(args: argparse.Namespace) -> int:
    from services.base import setup_logging
    from shared.bus.session import BusError, make_config, open_session
    from shared.bus.keys import Keys
    from shared.settings import REPO_ROOT, get_settings

    setup_logging()
    settings = get_settings()
    config = args.config or str(REPO_ROOT / "deploy" / "zenoh" / "router.json5")
    listen = args.listen
    if listen is None and os.environ.get("HUMANAV_ROUTER_LISTEN"):
        listen = [e for e in os.environ["HUMANAV_ROUTER_LISTEN"].split(",") if e]
    try:
        cfg = make_config(settings.bus, mode="router", config_file=config, listen=listen)
        session = open_session(cfg)
    except BusError as exc:
        raise CLIError(str(exc)) from exc
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    keys = Keys(settings.bus.robot_id)
    try:
        tok = session.liveliness().declare_token(keys.alive("router"))
        print(f"router up (pid {os.getpid()}), config {config}, listen {listen or 'from file'}", file=sys.stderr, flush=True)
        while not stop.is_set():
            stop.wait(0.5)
        tok.undeclare()
    finally:
        session.close()
    return 0


# ---------------------------------------------------------------------- up
def _selected(names: str | None) -> list[str]:
    from services import registry

    if names:
        out = []
        for n in names.split(","):
            try:
                spec = registry.get(n.strip())
            except registry.UnknownService as exc:
                raise CLIError(str(exc)) from exc
            out.append(spec.name)
        return out
    return [s.name for s in registry.SERVICES]


def cmd_up(args: argparse.Namespace) -> int:
    from services.launcher import LaunchError, Stack

    names = _selected(args.services)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    stack = Stack(port=args.port, stream=sys.stdout)
    try:
        stack.start_router()
        stack.wait_alive(["router"], timeout=args.timeout)
        for n in names:
            stack.start_service(n)
        stack.wait_alive(names, timeout=args.timeout)
        print(f"humanav up: router {stack.endpoint}; alive: {', '.join(names) or '(no services yet)'}", flush=True)
        deadline = time.monotonic() + args.duration if args.duration else None
        while not stop.is_set():
            dead = [c.name for c in list(stack.children.values()) if not c.alive()]
            if dead:
                c = stack.children[dead[0]]
                print(f"humanav up: {dead[0]} exited ({c.proc.returncode}); stopping\n{c.log_tail()}", file=sys.stderr)
                return 1
            if deadline and time.monotonic() > deadline:
                break
            stop.wait(0.2)
        return 0
    except LaunchError as exc:
        print(f"humanav up: {exc}", file=sys.stderr)
        return 1
    finally:
        codes = stack.stop_all()
        print(f"humanav up: stopped ({', '.join(f'{k}={v}' for k, v in codes.items())})", flush=True)


# ---------------------------------------------------------------------- ps / health
def _client_bus(timeout: float) -> Any:
    from shared.bus.session import open_bus

    return open_bus(wait_s=timeout)


def live_services(timeout: float = 1.0) -> dict[str, dict[str, Any]]:
    """name → {"alive": True, "heartbeat_age_s": float|None, "pid": int|None}."""
    from shared.bus.messages import Heartbeat

    with _client_bus(timeout) as bus:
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


def cmd_ps(args: argparse.Namespace) -> int:
    from shared.bus.session import BusError

    try:
        live = live_services(args.timeout)
    except BusError as exc:
        raise CLIError(f"{exc}") from exc
    if args.json:
        print(json.dumps(live, sort_keys=True))
        return 0
    if not live:
        print("no live services")
        return 0
    print(f"{'SERVICE':<16}{'PID':>8}  HEARTBEAT")
    for n, v in sorted(live.items()):
        age = "—" if v["heartbeat_age_s"] is None else f"{v['heartbeat_age_s'] * 1000:.0f} ms ago"
        print(f"{n:<16}{v['pid'] or '—':>8}  {age}")
    return 0


def cmd_health(args: argparse.Namespace) -> int:
    from shared.bus.session import BusError, open_bus
    from shared.bus.messages import Heartbeat
    from shared.settings import get_settings

    fresh = get_settings().bus.heartbeat_timeout_s
    try:
        with open_bus(wait_s=args.timeout) as bus:
            got = threading.Event()

            def on_hb(m: Heartbeat) -> None:
                if m.service == args.service and m.state != "stopping":
                    got.set()

            bus.subscribe(bus.keys.heartbeat(args.service), Heartbeat, on_hb)
            alive = bool(bus.alive(bus.keys.alive(args.service), timeout=args.timeout))
            beat = got.wait(max(fresh * 4, 0.5))
    except BusError as exc:
        print(f"unhealthy: {exc}", file=sys.stderr)
        return 1
    if alive and beat:
        print(f"{args.service}: healthy")
        return 0
    print(f"{args.service}: unhealthy (liveliness {'ok' if alive else 'missing'}, heartbeat {'fresh' if beat else 'stale'})")
    return 1


def cmd_settings(args: argparse.Namespace) -> int:
    from shared.settings import SettingsError, get_settings, settings_markdown

    if args.markdown:
        print(settings_markdown())
        return 0
    try:
        s = get_settings()
    except SettingsError as exc:
        raise CLIError(str(exc)) from exc
    data = s.model_dump(mode="json")
    for sec in data.values():
        if isinstance(sec, dict):
            for k in ("password", "token"):
                if sec.get(k):
                    sec[k] = "***"
    print(json.dumps(data, indent=None if args.json else 2, sort_keys=True))
    return 0
