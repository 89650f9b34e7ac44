"""Reliability benchmarks (issue 10): ``humanav bench fuzz | soak | load | datasafety``.

``humanav bench faults`` (the fault matrix) lives in services/cli/online_cli.py; the machinery
for all of them is the services/reliability/ package. Each prints one JSON object as the last stdout
line with ``--json`` and exits 1 when a goal is missed (a crash, a miscount, an error, an
inconsistent store, RSS growth over the limit).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path

from services.cli import CLIError
from services.cli.profiling import add_profile_args, profiled


def register(sub: argparse._SubParsersAction) -> None:
    """No top-level command."""


def register_bench(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("fuzz", help="≥ 10,000 malformed payloads on every subscribed key during a simulated mission: "
                                    "crashes, exact rejection count, goal reached")  # fmt: skip
    p.add_argument("--payloads", type=int, default=10_000, help="total malformed payloads (default 10,000)")
    p.add_argument("--rate", type=float, default=700.0, help="payloads per second (default 700)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-api", action="store_true", help="leave the api service (and its subscriptions) out")
    p.add_argument("--timeout", type=float, default=120.0, help="seconds to wait for the goal after fuzzing")
    p.add_argument("--logs", default=None, help="keep the services' logs in this directory")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=bench_fuzz)

    p = sub.add_parser("soak", help="the whole stack under continuous load for --minutes: RSS growth of every process")
    p.add_argument("--minutes", type=float, default=10.0, help="duration (≥ 3: minute 2 is compared with the last minute)")
    p.add_argument("--max-growth", type=float, default=10.0, help="allowed RSS growth in percent (default 10)")
    p.add_argument("--logs", default=None)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=bench_soak)

    p = sub.add_parser("load", help="the API under concurrent status and destination requests (httpx async)")
    p.add_argument("--clients", type=int, default=50)
    p.add_argument("--seconds", type=float, default=30.0)
    p.add_argument("--destination-every", type=int, default=10,
                   help="every N-th request of a client is a POST destination (0 = status only; default 10)")
    p.add_argument("--logs", default=None)
    p.add_argument("--json", action="store_true")
    add_profile_args(p, "the load client (the API runs in its own process)")
    p.set_defaults(func=bench_load)

    p = sub.add_parser("datasafety", help="kill -9 of the API and of behavioural-map builds at random moments: "
                                          "store consistent, earlier maps and artefacts intact")  # fmt: skip
    p.add_argument("--trials", type=int, default=20, help="kills of each kind (default 20)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--only", choices=("api", "build"), default=None, help="run one kind of trial only")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=bench_datasafety)


def _say(args: argparse.Namespace, prefix: str) -> Callable[[str], None]:
    if args.json:
        return lambda m: None
    return lambda m: print(f"{prefix}: {m}", file=sys.stderr, flush=True)


def bench_fuzz(args: argparse.Namespace) -> int:
    from services.launcher import LaunchError
    from services.reliability.common import ReliabilityError
    from services.reliability.fuzz import run_fuzz

    if args.payloads < 1:
        raise CLIError("--payloads must be at least 1")
    try:
        res = run_fuzz(payloads=args.payloads, rate=args.rate, seed=args.seed, with_api=not args.no_api,
                       timeout=args.timeout, log_dir=Path(args.logs) if args.logs else None, say=_say(args, "fuzz"))  # fmt: skip
    except (LaunchError, ReliabilityError) as exc:
        raise CLIError(str(exc)) from exc
    print(json.dumps(res))
    ok = res["crashes"] == 0 and res["exact"] and res["goal_reached"] and res["bad_commands_applied"] == 0
    return 0 if ok else 1


def bench_soak(args: argparse.Namespace) -> int:
    from services.launcher import LaunchError
    from services.reliability.soak import run_soak

    if args.minutes < 3:
        raise CLIError("--minutes must be at least 3 (minute 2 is compared with the last minute)")
    try:
        res = run_soak(seconds=args.minutes * 60.0, log_dir=Path(args.logs) if args.logs else None, say=_say(args, "soak"))
    except LaunchError as exc:
        raise CLIError(str(exc)) from exc
    res["max_growth_allowed_pct"] = args.max_growth
    res["ok"] = bool(res["crashes"] == 0 and res["max_growth_pct"] is not None and res["max_growth_pct"] <= args.max_growth)
    print(json.dumps(res))
    return 0 if res["ok"] else 1


def bench_load(args: argparse.Namespace) -> int:
    from services.launcher import LaunchError
    from services.reliability.load import run_load

    if args.clients < 1 or args.seconds <= 0:
        raise CLIError("--clients must be ≥ 1 and --seconds > 0")
    try:
        with profiled(args):
            res = run_load(clients=args.clients, seconds=args.seconds, destination_every=args.destination_every,
                           log_dir=Path(args.logs) if args.logs else None, say=_say(args, "load"))  # fmt: skip
    except LaunchError as exc:
        raise CLIError(str(exc)) from exc
    print(json.dumps(res))
    return 0 if res["errors"] == 0 and res["api_alive"] else 1


def bench_datasafety(args: argparse.Namespace) -> int:
    from services.launcher import LaunchError
    from services.reliability.common import ReliabilityError
    from services.reliability.datasafety import run_datasafety

    if args.trials < 1:
        raise CLIError("--trials must be at least 1")
    try:
        res = run_datasafety(args.trials, seed=args.seed, only=args.only, log=_say(args, "datasafety"))
    except (LaunchError, ReliabilityError) as exc:
        raise CLIError(str(exc)) from exc
    print(json.dumps(res))
    return 0 if res["consistent"] else 1
