"""Core commands: run, router, up, ps, health, settings."""

from __future__ import annotations

import argparse
import json
import sys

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
    p.add_argument("--realtime", action="store_true",
                   help="SCHED_FIFO (needs the privilege): forwarding on time on a busy machine")
    p.set_defaults(func=cmd_router)

    p = sub.add_parser("up", help="start the router and every service, stream their logs, stop on Ctrl-C")
    p.add_argument("--services", default=None,
                   help="comma-separated subset (default: every service but the optional ones, e.g. the recorder)")
    p.add_argument("--record", action="store_true", help="also run the recorder (first): MCAP files under record.dir")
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
    from shared.settings import get_settings

    settings = get_settings()  # a SettingsError: one line per bad field, exit 2 (services.cli.main)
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
    from services.router import run_router
    from shared.bus.session import BusError

    try:
        return run_router(args.config, args.listen, realtime=args.realtime)
    except BusError as exc:
        raise CLIError(str(exc)) from exc


# ---------------------------------------------------------------------- up
def _selected(names: str | None, record: bool = False) -> list[str]:
    """The services to start, optional ones (the recorder) first so they see everything from the start."""
    from services import registry

    if names:
        out = []
        for n in names.split(","):
            try:
                spec = registry.get(n.strip())
            except registry.UnknownService as exc:
                raise CLIError(str(exc)) from exc
            out.append(spec.name)
    else:
        out = [s.name for s in registry.DEFAULT_SERVICES]
    if record and "recorder" not in out:
        out.append("recorder")
    return sorted(out, key=lambda n: (registry.get(n).profile is None, out.index(n)))


def cmd_up(args: argparse.Namespace) -> int:
    from services.launcher import next_steps, run_up
    from shared.bus.session import BusError
    from shared.settings import get_settings

    settings = get_settings()  # a bad settings variable: one line per field, exit 2, before anything starts
    names = _selected(args.services, args.record)
    try:
        return run_up(names, port=args.port, timeout=args.timeout, duration=args.duration,
                      hint=lambda: next_steps(settings, names))  # fmt: skip
    except BusError as exc:
        raise CLIError(str(exc)) from exc


# ---------------------------------------------------------------------- ps / health
def cmd_ps(args: argparse.Namespace) -> int:
    from services.health import live_services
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
    from services.health import service_health
    from shared.bus.session import BusError

    try:
        alive, beat = service_health(args.service, args.timeout)
    except BusError as exc:
        print(f"unhealthy: {exc}", file=sys.stderr)
        return 1
    if alive and beat:
        print(f"{args.service}: healthy")
        return 0
    print(f"{args.service}: unhealthy (liveliness {'ok' if alive else 'missing'}, heartbeat {'fresh' if beat else 'stale'})")
    return 1


def cmd_settings(args: argparse.Namespace) -> int:
    from shared.settings import get_settings, settings_markdown

    if args.markdown:
        print(settings_markdown())
        return 0
    s = get_settings()
    data = s.model_dump(mode="json")
    for sec in data.values():
        if isinstance(sec, dict):
            for k in ("password", "token"):
                if sec.get(k):
                    sec[k] = "***"
    print(json.dumps(data, indent=None if args.json else 2, sort_keys=True))
    return 0
