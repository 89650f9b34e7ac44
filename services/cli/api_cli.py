"""``humanav bench api``: HTTP destination → Mission on the bus, through real processes
(services/reliability/api_latency.py)."""

from __future__ import annotations

import argparse
import json
import sys


def register(sub: argparse._SubParsersAction) -> None:
    """No top-level command (the API runs as ``humanav run api``)."""


def register_bench(bench_sub: argparse._SubParsersAction) -> None:
    p = bench_sub.add_parser("api", help="destination → mission latency through the real api process (p50/p99 ms)")
    p.add_argument("--requests", type=int, default=100, help="number of destinations (default 100)")
    p.add_argument("--map", default="cross", help="bundled map to plan on (default cross)")
    p.add_argument("--json", action="store_true", help="print JSON as the last line")
    p.set_defaults(func=cmd_bench_api)


def cmd_bench_api(args: argparse.Namespace) -> int:
    from services.cli import CLIError
    from services.launcher import LaunchError
    from services.reliability.api_latency import destination_latency
    from services.reliability.common import ReliabilityError

    if args.requests < 1:
        raise CLIError("--requests must be at least 1")
    try:
        result = destination_latency(requests=args.requests, map_name=args.map)
    except (LaunchError, ReliabilityError) as exc:
        raise CLIError(str(exc)) from exc
    if not args.json:
        print(f"destination → mission: p50 {result['destination_to_mission_ms_p50']} ms, "
              f"p99 {result['destination_to_mission_ms_p99']} ms over {result['ok']} requests", file=sys.stderr)  # fmt: skip
    print(json.dumps(result))
    return 0 if result["ok"] and not result["errors"] else 1
