"""Online-service benchmarks: ``humanav bench loop`` (services/reliability/loop.py), ``humanav bench chain``
(the chain's own work in process, services/reliability/chain_work.py), ``humanav bench faults`` (the issue 10
fault matrix, services/reliability/faults.py) and ``humanav bench harness`` (the test harness's start-up and
teardown per test, services/reliability/harness_bench.py)."""

from __future__ import annotations

import argparse
import json
import sys

from services.cli import CLIError
from services.cli.profiling import add_profile_args, profiled


def register(sub: argparse._SubParsersAction) -> None:
    return None


def register_bench(sub: argparse._SubParsersAction) -> None:
    from services.reliability.faults import FAULT_ORDER, FAULTS

    p = sub.add_parser("loop", help="control-loop latency: odometry published → torque command received (motor bridge)")
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--rate", type=float, default=100.0, help="odometry rate (Hz)")
    p.add_argument("--warmup", type=float, default=2.0)
    p.add_argument("--scenario", choices=("crossing",), default=None,
                   help="crossing: people cross the walker's way all along (perception → detour → command on the loop)")
    p.add_argument("--topology", choices=("router", "peer"), default=None,
                   help="bus topology of the stack (default: bus.topology); the raw chain runs in the same one")
    p.add_argument("--no-floor", action="store_true", help="skip the raw-zenoh chain run next to the stack")
    p.add_argument("--realtime", action="store_true", default=None,
                   help="router, control chain (bus.realtime_services) and the raw chain on SCHED_FIFO (default: bus.realtime)")
    p.add_argument("--json", action="store_true")
    add_profile_args(p, "the benchmark driver (the services run in their own processes)")
    p.set_defaults(func=bench_loop)

    p = sub.add_parser("chain", help="the control chain's own Python work per odometry sample, in process (localiser, "
                       "controller, the bridge's decode; µs), spaced as at 100 Hz and back to back, next to the raw chain's")
    p.add_argument("--samples", type=int, default=500)
    p.add_argument("--gap-ms", type=float, default=10.0, help="spacing of the samples (ms; 10 = the 100 Hz chain)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=bench_chain)

    p = sub.add_parser(
        "faults",
        help="fault injection during a simulated mission: SIGKILL / SIGSTOP 2 s / restart of every service and a router "
        "restart → zero applied torque (ms), recovery (s), bad commands applied",
    )
    p.add_argument("--services", default=",".join(FAULT_ORDER),
                   help="comma-separated services to fault (default: every online service)")  # fmt: skip
    p.add_argument("--faults", default=",".join(FAULTS), help="comma-separated: " + ", ".join(FAULTS))
    p.add_argument("--trials", type=int, default=3, help="repetitions of the controller SIGKILL / SIGSTOP (worst reported)")
    p.add_argument("--hold", type=float, default=2.0, help="SIGSTOP duration before SIGCONT (s)")
    p.add_argument("--no-router", action="store_true", help="skip the router restart")
    p.add_argument("--logs", default=None, help="keep the services' logs in this directory")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=bench_faults)

    p = sub.add_parser("harness", help="test-harness cost per test: fresh router + services alive, then all stopped (s)")
    p.add_argument("--services", default="motor-bridge,controller", help="comma-separated services started per trial")
    p.add_argument("--trials", type=int, default=5)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=bench_harness)


def _stderr(m: str) -> None:
    print(m, file=sys.stderr, flush=True)


def bench_loop(args: argparse.Namespace) -> int:
    from services.launcher import LaunchError
    from services.reliability.common import ReliabilityError
    from services.reliability.loop import loop_latency

    try:
        with profiled(args):
            res = loop_latency(seconds=args.seconds, rate_hz=args.rate, warmup_s=args.warmup,
                               crossing=args.scenario == "crossing", say=_stderr, topology=args.topology,
                               floor=not args.no_floor, realtime=args.realtime)  # fmt: skip
    except (LaunchError, ReliabilityError) as exc:
        raise CLIError(str(exc)) from exc
    print(json.dumps(res))
    return 0


def bench_chain(args: argparse.Namespace) -> int:
    """The chain's per-sample work in process (services.reliability.chain_work); JSON on the last line."""
    from services.reliability.chain_work import chain_work
    from services.reliability.common import ReliabilityError

    if args.samples < 10 or args.gap_ms < 0:
        raise CLIError("--samples must be ≥ 10 and --gap-ms ≥ 0")
    try:
        res = chain_work(samples=args.samples, gap_ms=args.gap_ms)
    except ReliabilityError as exc:
        raise CLIError(str(exc)) from exc
    if not args.json:
        for label in ("spaced", "back_to_back"):
            r = res[label]
            print(f"{label:>12}: localiser {r['localiser']['p50_us']} µs, controller {r['controller']['p50_us']} µs, "
                  f"bridge decode {r['bridge_decode']['p50_us']} µs, total {r['total']['p50_us']} µs p50 "
                  f"({r['total']['p99_us']} p99); raw chain {r['floor']['p50_us']} µs: {r['total_over_floor_p50']} ×",
                  file=sys.stderr)  # fmt: skip
    print(json.dumps(res))
    return 0


def bench_faults(args: argparse.Namespace) -> int:
    """Issue 10 fault matrix (services.reliability.faults.run_fault_matrix); JSON on the last line."""
    from pathlib import Path

    from services.launcher import LaunchError
    from services.reliability.common import ReliabilityError
    from services.reliability.faults import run_fault_matrix

    services = [s.strip() for s in args.services.split(",") if s.strip()]
    faults = [f.strip() for f in args.faults.split(",") if f.strip()]
    say = (lambda m: print(f"faults: {m}", file=sys.stderr, flush=True)) if not args.json else None
    try:
        res = run_fault_matrix(services, faults, trials=args.trials, hold_s=args.hold, router=not args.no_router,
                               log_dir=Path(args.logs) if args.logs else None, log=say)  # fmt: skip
    except (LaunchError, ReliabilityError) as exc:
        raise CLIError(str(exc)) from exc
    if not args.json:
        for r in res["runs"]:
            zero, rec = r["zero_torque_ms"], r["recover_s"]
            print(f"{r['service']:>13}:{r['fault']:<8} zero {zero} ms  recover {rec if rec is None else round(rec, 2)} s  "
                  f"{r['note']}", file=sys.stderr)  # fmt: skip
    print(json.dumps(res))
    return 0 if res["bad_commands_applied"] == 0 and not res["crashes"] else 1


def bench_harness(args: argparse.Namespace) -> int:
    """Harness start-up / teardown per test (services.reliability.harness_bench); JSON on the last line."""
    from services.launcher import LaunchError
    from services.reliability.harness_bench import harness_startup

    if args.trials < 1:
        raise CLIError("--trials must be ≥ 1")
    names = [s.strip() for s in args.services.split(",") if s.strip()]
    try:
        res = harness_startup(names, trials=args.trials, say=None if args.json else _stderr)
    except LaunchError as exc:
        raise CLIError(str(exc)) from exc
    print(json.dumps(res))
    return 0
