"""Online-service benchmarks: ``humanav bench loop`` and ``humanav bench faults``."""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import threading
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

    p = sub.add_parser("faults", help="controller SIGKILL / SIGSTOP → zero applied torque at the motor bridge (ms)")
    p.add_argument("--trials", type=int, default=5)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=bench_controller_faults)


def straight_mission(x0: float, y0: float, x1: float, y1: float, mission_id: str = "bench") -> Any:
    """A straight route with Straight references along it (used when no behavioural map is available)."""
    from shared.messages import CellReference, Mission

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
        from shared.behavioural_map import BehaviouralMap, default_bmap_path
        from shared.maps import load_map
        from shared.route_reference import route_reference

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
    from shared.messages import MotorState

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


def bench_controller_faults(args: argparse.Namespace) -> int:
    import numpy as np

    from services.harness import Harness
    from shared.messages import Confidence, MotorState, Pose, WheelState

    out: dict[str, list[float]] = {"sigkill": [], "sigstop": []}
    with Harness(env={"HUMANAV_MOTOR__DRIVER": "null", "HUMANAV_LOG_LEVEL": "WARNING"}) as h:
        h.start("motor-bridge")
        states = h.collect(h.keys.motor_state, MotorState)
        stop = threading.Event()

        def feed() -> None:  # a person walking 0.5 rad off the reference, unconfident classifier
            seq = 0
            while not stop.is_set():
                h.publish(h.keys.wheels, WheelState(seq=seq, alpha_left_rad=0.0, alpha_right_rad=0.0))
                h.publish(h.keys.confidence, Confidence(seq=seq, p_left=0.45, p_right=0.45, p_straight=0.1, latent=[0.0] * 5))
                h.publish(h.keys.pose, Pose(seq=seq, x_m=3.0, y_m=10.0, theta_rad=-0.5, v_mps=0.6, odom_seq=seq))
                seq += 1
                time.sleep(0.01)

        th = threading.Thread(target=feed, daemon=True)
        th.start()
        try:
            for trial in range(args.trials):
                for kind, sig in (("sigkill", signal.SIGKILL), ("sigstop", signal.SIGSTOP)):
                    if "controller" in h.stack.children:
                        h.stack.stop("controller")
                    h.start("controller")
                    h.publish(h.keys.mission, straight_mission(0.0, 10.0, 20.0, 10.0, f"f{trial}{kind}"))
                    states.wait_for(lambda m: m.state == "ok" and abs(m.applied_left_nm) > 0.5, timeout=10,
                                    since=len(states.messages))  # fmt: skip
                    n = len(states.items)
                    t_sig = time.time()
                    h.stack.signal("controller", sig)
                    first = states.wait_for(lambda m: m.applied_left_nm == 0.0 and m.applied_right_nm == 0.0, timeout=5, since=n)
                    t_zero = next(t for t, m in states.items[n:] if m is first)
                    out[kind].append((t_zero - t_sig) * 1000.0)
                    if sig == signal.SIGSTOP:
                        h.stack.signal("controller", signal.SIGCONT)
        finally:
            stop.set()
            th.join()
    res = {
        "sigkill_zero_torque_ms": round(float(np.max(out["sigkill"])), 2),
        "sigstop_zero_torque_ms": round(float(np.max(out["sigstop"])), 2),
        "sigkill_median_ms": round(float(np.median(out["sigkill"])), 2),
        "sigstop_median_ms": round(float(np.median(out["sigstop"])), 2),
        "trials": args.trials,
        "watchdog_s": 0.1,
    }
    print(json.dumps(res))
    return 0
