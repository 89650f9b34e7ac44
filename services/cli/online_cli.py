"""Online-service benchmarks: ``humanav bench loop`` and ``humanav bench faults`` (issue 10 fault matrix, services/reliability.py)."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from typing import Any

from services.cli import CLIError


def register(sub: argparse._SubParsersAction) -> None:
    return None


def register_bench(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("loop", help="control-loop latency: odometry published → torque command received (motor bridge)")
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--rate", type=float, default=100.0, help="odometry rate (Hz)")
    p.add_argument("--warmup", type=float, default=2.0)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=bench_loop)

    p = sub.add_parser(
        "faults",
        help="fault injection during a simulated mission: SIGKILL / SIGSTOP 2 s / restart of every service and a router "
        "restart → zero applied torque (ms), recovery (s), bad commands applied",
    )
    p.add_argument("--services", default=",".join(("controller", "localiser", "reconstructor", "classifier", "motor-bridge")),
                   help="comma-separated services to fault (default: all five online services)")
    p.add_argument("--faults", default="sigstop,sigkill,restart", help="comma-separated: sigstop, sigkill, restart")
    p.add_argument("--trials", type=int, default=3, help="repetitions of the controller SIGKILL / SIGSTOP (worst reported)")
    p.add_argument("--hold", type=float, default=2.0, help="SIGSTOP duration before SIGCONT (s)")
    p.add_argument("--no-router", action="store_true", help="skip the router restart")
    p.add_argument("--logs", default=None, help="keep the services' logs in this directory")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=bench_faults)


def straight_mission(x0: float, y0: float, x1: float, y1: float, mission_id: str = "bench") -> Any:
    """A straight route with Straight references along it (used when no behavioural map is available)."""
    from shared.bus.messages import CellReference, Mission

    n = max(2, int(math.hypot(x1 - x0, y1 - y0) / 0.2))
    xs = [x0 + (x1 - x0) * i / (n - 1) for i in range(n)]
    ys = [y0 + (y1 - y0) * i / (n - 1) for i in range(n)]
    th = math.atan2(y1 - y0, x1 - x0)
    cells = {}
    for x, y in zip(xs, ys, strict=True):
        ix, iy = int(math.floor(x)), int(math.floor(y))
        cells[(ix, iy)] = CellReference(ix=ix, iy=iy, cls="straight", theta_rad=th, kappa_1pm=0.0, z=[0.0] * 5, support=1.0)
    return Mission(mission_id=mission_id, map_hash="", goal_x_m=x1, goal_y_m=y1, cell_m=1.0, origin_x_m=0.0,
                   origin_y_m=0.0, route_x_m=xs, route_y_m=ys, route_theta_rad=[th] * n, route_kappa_1pm=[0.0] * n,
                   cells=list(cells.values()))  # fmt: skip


def _mission_for(start: tuple[float, float, float], goal: tuple[float, float], map_name: str) -> Any:
    """The real route reference when the behavioural map is available, else a straight mission."""
    try:
        from shared.bmap.artefact import BehaviouralMap, default_bmap_path
        from shared.maps.loading import load_map
        from shared.bmap.route_reference import route_reference

        fmap = load_map(map_name)
        bmap = BehaviouralMap.load(default_bmap_path(map_name), fmap=fmap)
        return route_reference(bmap, fmap, start[:2], goal, theta0=start[2]).to_mission("bench")
    except Exception as exc:  # noqa: BLE001
        print(f"bench: no behavioural-map route ({type(exc).__name__}: {exc}); using a straight mission", file=sys.stderr)
        return straight_mission(start[0], start[1], goal[0], goal[1])


def bench_loop(args: argparse.Namespace) -> int:
    import numpy as np

    from services import registry
    from services.harness import Harness
    from shared.bus.messages import MotorState

    five = ["motor-bridge", "localiser", "reconstructor", "classifier", "controller"]
    missing = [n for n in five if not registry.get(n).exists()]
    if missing:
        raise CLIError(f"services not in this build yet: {', '.join(missing)}")
    start = (2.0, 10.0, 0.0)  # cross map, west arm, heading east
    env = {
        "HUMANAV_MOTOR__DRIVER": "sim",
        "HUMANAV_MOTOR__RATE_HZ": str(args.rate),
        "HUMANAV_CONTROLLER__TRIGGER": "pose",
        "HUMANAV_MAPS__ACTIVE": "cross",
        "HUMANAV_LOCALISER__INITIAL_POSE": json.dumps(list(start)),
        "HUMANAV_SIM__SCENARIO": json.dumps({"map": "cross", "start": list(start), "goal": [18.0, 10.0], "profile": "diligent"}),
        "HUMANAV_LOG_LEVEL": "WARNING",
    }
    with Harness(env=env) as h:
        h.start(*five, timeout=120)
        states = h.collect(h.keys.motor_state, MotorState)
        h.publish(h.keys.mission, _mission_for(start, (18.0, 10.0), "cross"))
        time.sleep(args.warmup)
        n0 = len(states.messages)
        t0 = time.monotonic()
        time.sleep(args.seconds)
        t1 = time.monotonic()
        window = states.messages[n0:]
    if len(window) < 2:
        raise CLIError("no motor state received: is the motor bridge running?")
    lat = np.array([m.cmd_latency_ms for m in window if m.cmd_latency_ms >= 0])
    res = {
        "p50_ms": round(float(np.percentile(lat, 50)), 3) if len(lat) else None,
        "p99_ms": round(float(np.percentile(lat, 99)), 3) if len(lat) else None,
        "max_ms": round(float(lat.max()), 3) if len(lat) else None,
        "dropped": int(window[-1].dropped_total - window[0].dropped_total),
        "matched": int(window[-1].matched_total - window[0].matched_total),
        "samples": len(window),
        "rate_hz": round(len(window) / (t1 - t0), 2),
        "target_rate_hz": args.rate,
        "seconds": args.seconds,
    }
    print(json.dumps(res))
    return 0


def bench_faults(args: argparse.Namespace) -> int:
    """Issue 10 fault matrix (services.reliability.MissionRun); JSON on the last line."""
    import tempfile
    from pathlib import Path

    from services import registry
    from services.harness import Harness
    from services.launcher import LaunchError
    from services.reliability import EXPECTED_EFFECT, FAULTS, FIVE, MissionRun, ReliabilityError, fault_summary
    from shared.settings import get_settings

    services = [s.strip() for s in args.services.split(",") if s.strip()]
    faults = [f.strip() for f in args.faults.split(",") if f.strip()]
    for s in services:
        if s not in FIVE:
            raise CLIError(f"unknown service {s!r}; choose from {', '.join(FIVE)}")
    for f in faults:
        if f not in FAULTS:
            raise CLIError(f"unknown fault {f!r}; choose from {', '.join(FAULTS)}")
    missing = [n for n in FIVE if not registry.get(n).exists()]
    if missing:
        raise CLIError(f"services not in this build yet: {', '.join(missing)}")
    say = (lambda m: print(f"faults: {m}", file=sys.stderr, flush=True)) if not args.json else (lambda m: None)
    router: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="humanav-faults-") as tmp:
        log_dir = Path(args.logs) if args.logs else Path(tmp) / "logs"
        try:
            with Harness(env={"HUMANAV_LOG_LEVEL": "WARNING"}, log_dir=log_dir) as h:
                run = MissionRun(h, log=say).open()
                for svc in services:
                    for fault in faults:
                        run.inject(svc, fault, hold_s=args.hold)
                if "controller" in services:
                    for _ in range(max(0, args.trials - 1)):
                        for fault in ("sigkill", "sigstop"):
                            if fault in faults:
                                run.inject("controller", fault, hold_s=args.hold)
                if not args.no_router:
                    router = run.router_restart()
                crashed = run.crashed()
                bad = run.bad_commands_applied()
        except (LaunchError, ReliabilityError) as exc:
            raise CLIError(str(exc)) from exc
    summ = fault_summary(run.results)
    zero = summ["zero_torque_ms"]
    res: dict[str, Any] = {
        "zero_torque_ms": zero,
        "recover_s": summ["recover_s"],
        "bad_commands_applied": bad,
        "router_restart_recover_s": router.get("router_restart_recover_s"),
        "sigkill_zero_torque_ms": zero.get("controller:sigkill"),
        "sigstop_zero_torque_ms": zero.get("controller:sigstop"),
        "startup_s": summ["startup_s"],
        "alive_to_guiding_s": summ["alive_to_guiding_s"],
        "held_zero": summ["held_zero"],
        "router": router,
        "crashes": len(crashed),
        "motor_states_checked": run.states_seen,
        "bad_examples": run.bad_examples,
        "segments": run.segments,
        "trials": args.trials,
        "hold_s": args.hold,
        "watchdog_s": get_settings().motor.watchdog_s,
        "confidence_timeout_s": get_settings().controller.confidence_timeout_s,
        "notes": summ["notes"],
        "effects": {s: EXPECTED_EFFECT[s] for s in services},
        "runs": [r.to_dict() for r in run.results],
    }
    if not args.json:
        for r in run.results:
            print(f"{r.service:>13}:{r.fault:<8} zero {r.zero_torque_ms if r.zero_torque_ms is None else round(r.zero_torque_ms, 1)} ms"
                  f"  recover {r.recover_s if r.recover_s is None else round(r.recover_s, 2)} s  {r.note}", file=sys.stderr)
    print(json.dumps(res))
    return 0 if bad == 0 and not crashed else 1
