"""``humanav demo``: parses the arguments and runs :func:`services.demo.runner.run_demo` (the runner,
its stack and in-process modes, the files it writes: see :mod:`services.demo`).

Prints the table of the runs and the summary; with ``--json`` the last stdout line is
``{"runs": [...], "summary": {...}}``. Exit 1 when a run failed or the stack did not start.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from services.cli import CLIError
from services.demo.plan import DEFAULT_CONTROLLERS, DEFAULT_PROFILES, SCENARIO_CONTROLLERS, SCENARIO_PROFILES


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demo",
        help="run every person profile × controller through the whole stack in simulation; metrics + plots",
        description="Scenario runner: simulated people push the walker through the real stack (router + services, "
        "sim motor driver). Writes metrics.json, plots and a summary table.",
    )
    p.add_argument("--map", default="cross", help="bundled map name or map file (default: cross); comma-separated for several")
    p.add_argument("--profiles", default=None,
                   help=f"comma-separated person profiles (default: {','.join(DEFAULT_PROFILES)}, plus the map's extra "
                   "demo profiles, e.g. reckless on povo2Atrium)")
    p.add_argument("--controllers", default=None,
                   help="comma-separated: behavioural, baseline, fixed-lambda, unguided (no torque) "
                   f"(default: {','.join(DEFAULT_CONTROLLERS)}; "
                   f"with --scenario: {','.join(SCENARIO_CONTROLLERS)})")
    p.add_argument("--scenario", default=None,
                   help="other people in the world (shared.sim.scenario.SCENARIOS): crossing (one crosses the walker's "
                   "path as it gets there), crowd "
                   "(that one, a real THÖR3 person crossing, a real ETH/UCY person coming the other way); profiles "
                   f"default to {','.join(SCENARIO_PROFILES)}; with --people N each person meets them at other times "
                   "and places")
    p.add_argument("--out", default="demo-out", help="output directory (default: demo-out/)")
    p.add_argument("--timeout", type=float, default=None, help="seconds per run before giving up (default sim.mission_timeout_s)")
    p.add_argument("--parallel", type=int, default=2, help="runs executed at the same time (robots on one router; default 2)")
    p.add_argument("--seed", type=int, default=0, help="person seed: noise, and the alternative person's own roadmap")
    p.add_argument("--people", type=int, default=1,
                   help="people per profile (seeds --seed … --seed+N−1); the summary pools them, the plots show the first")
    p.add_argument("--start", default=None, help="override the start pose 'x,y,theta'")
    p.add_argument("--goal", default=None, help="override the goal: 'x,y' or a place name")
    p.add_argument("--wrong-goal", default=None, help="override the wrong exit: 'x,y' or a place name")
    p.add_argument("--tracks", nargs="+", default=None, metavar="TRACK.csv",
                   help="closed loop with recorded people: each t,x,y file is walked by a 'track' person (its own path, "
                        "yielding to the guidance) from its first to its last point, the mission's goal; one map")
    p.add_argument("--no-api", action="store_true", help="publish the mission on the bus instead of POSTing to the API")
    p.add_argument("--in-process", action="store_true",
                   help="run every scenario in this process without the bus (services/demo/in_process.py: ground-truth pose; "
                   "for quick parameter studies — the real stack's numbers are the ones of record)")
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--verbose", action="store_true", help="stream the services' logs to stderr")
    p.add_argument("--json", action="store_true", help="print the runs and summary as JSON (last stdout line)")
    p.set_defaults(func=cmd_demo)


def _point(s: str | None) -> Any:
    """``'x,y[,theta]'`` → a list of floats; anything else (a place name) as given; None stays None."""
    if s is None:
        return None
    parts = s.split(",")
    try:
        return [float(v) for v in parts]
    except ValueError:
        return s


def _names(s: str) -> list[str]:
    return [v.strip() for v in s.split(",") if v.strip()]


def cmd_demo(args: argparse.Namespace) -> int:
    from services.demo.plan import DemoError, plan_specs, plan_track_specs
    from services.demo.runner import run_demo
    from shared.settings import get_settings
    from shared.sim.metrics import table

    settings = get_settings()
    skipped: list[dict[str, str]] = []
    try:
        if args.tracks:
            if len(_names(args.map)) != 1 or args.profiles or args.people != 1 or args.scenario:
                raise DemoError("--tracks takes one --map (the one they were recorded in) and no --profiles / --people "
                                "/ --scenario")
            specs = plan_track_specs(_names(args.map)[0], args.tracks, settings, skipped=skipped,
                                     controllers=_names(args.controllers) if args.controllers else DEFAULT_CONTROLLERS)
            for sk in skipped:
                print(f"skipped {sk['file']}: {sk['reason']}", file=sys.stderr)
            if not specs:
                raise DemoError(f"no track the walker can walk ({len(skipped)} skipped)")
        else:
            specs = plan_specs(_names(args.map), settings, profiles=_names(args.profiles) if args.profiles else None,
                               controllers=_names(args.controllers) if args.controllers else None, seed=args.seed,
                               people=args.people, start=_point(args.start), goal=_point(args.goal),
                               wrong_goal=_point(args.wrong_goal), scenario=args.scenario)  # fmt: skip
        result = run_demo(specs, settings, Path(args.out), in_process=args.in_process, parallel=args.parallel,
                          no_api=args.no_api, verbose=args.verbose, timeout=args.timeout, plots=not args.no_plots)  # fmt: skip
    except DemoError as exc:
        raise CLIError(str(exc)) from None
    if result is None:
        return 1
    runs, summ = result["runs"], result["summary"]
    if args.tracks:
        summ["skipped_tracks"] = skipped
    good = [r for r in runs if "error" not in r]
    print(table(good) if good else "no successful run")
    for r in runs:
        if "error" in r:
            print(f"FAILED {r['map']}/{r['profile']}/{r['controller']}: {r['error'][:500]}")
    print(json.dumps({k: v for k, v in summ.items() if k != "by_map"}, indent=None if args.json else 2))
    if args.json:
        print(json.dumps(result))
    return 0 if good and len(good) == len(runs) else 1


def register_bench(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("detour", help="the perception → detour → command path's cost to the control loop (crossing runs, "
                                      "in process; p99 with people − p99 without)")  # fmt: skip
    p.add_argument("--map", default="cross", help="cross or povo2Atrium (default cross)")
    p.add_argument("--people", type=int, default=5, help="crossing runs, each person k meeting the crossing at its own time")
    p.add_argument("--seconds", type=float, default=25.0, help="longest run (s of simulated time)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=bench_detour)


def bench_detour(args: argparse.Namespace) -> int:
    from shared.settings import get_settings
    from shared.sim.obstacle_bench import detour_bench
    from shared.sim.scenario import CROSSING

    if args.map not in CROSSING:
        raise CLIError(f"--map must be one of {', '.join(CROSSING)}")
    if args.people < 1 or args.seconds <= 0:
        raise CLIError("--people must be ≥ 1 and --seconds > 0")
    res = detour_bench(get_settings(), map_name=args.map, people=args.people, seconds=args.seconds, seed=args.seed)
    if not args.json:
        print(f"control step p99 {res['control_step']['p99_ms']} ms with people, {res['control_step_baseline']['p99_ms']} "
              f"ms without: +{res['added_p99_ms']} ms", flush=True)  # fmt: skip
    print(json.dumps(res))
    return 0
