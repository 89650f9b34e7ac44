"""``humanav demo``: the whole stack in simulation.

Until the scenario runner lands this brings up the router and every service that
exists (sim driver), shows they are alive, and shuts everything down cleanly.
"""

from __future__ import annotations

import argparse
import json
import sys
import time


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="run the whole stack in simulation on the bundled map and models")
    p.add_argument("--seconds", type=float, default=3.0, help="how long to keep the stack up")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_demo)


def cmd_demo(args: argparse.Namespace) -> int:
    from services import registry
    from services.launcher import LaunchError, Stack
    from shared.bus import open_bus
    from shared.keys import Keys
    from shared.settings import BusSettings

    names = [s.name for s in registry.available() if s.name != "api"]
    stack = Stack(stream=None if args.json else sys.stderr, env={"HUMANAV_MOTOR__DRIVER": "sim"})
    try:
        stack.start_router()
        stack.wait_alive(["router"], timeout=30)
        for n in names:
            stack.start_service(n)
        stack.wait_alive(names, timeout=90)
        keys = Keys()
        with open_bus(BusSettings(connect=[stack.endpoint]), wait_s=5) as bus:
            time.sleep(args.seconds)
            alive = sorted(keys.service_from_alive(k) for k in bus.alive())
        result = {"alive": alive, "expected": ["router", *names]}
        print("alive:", ", ".join(alive), file=sys.stderr)
    except LaunchError as exc:
        print(f"demo: {exc}", file=sys.stderr)
        return 1
    finally:
        codes = stack.stop_all()
    result["exit_codes"] = codes
    ok = set(result["expected"]) <= set(alive) and all(c == 0 for c in codes.values())
    print(json.dumps(result) if args.json else f"demo: {'ok' if ok else 'FAILED'} (exit codes {codes})")
    return 0 if ok else 1
