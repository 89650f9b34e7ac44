"""Reliability benchmarks (issue 10): ``humanav bench fuzz | soak | load | datasafety``.

``humanav bench faults`` (the fault matrix) lives in services/cli/online_cli.py; the machinery
for all of them is services/reliability.py. Each prints one JSON object as the last stdout
line with ``--json`` and exits 1 when a goal is missed (a crash, a miscount, an error, an
inconsistent store, RSS growth over the limit).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from services.cli import CLIError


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
    p.set_defaults(func=bench_load)

    p = sub.add_parser("datasafety", help="kill -9 of the API and of behavioural-map builds at random moments: "
                                          "store consistent, earlier maps and artefacts intact")  # fmt: skip
    p.add_argument("--trials", type=int, default=20, help="kills of each kind (default 20)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--only", choices=("api", "build"), default=None, help="run one kind of trial only")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=bench_datasafety)


def _say(args: argparse.Namespace, prefix: str) -> Any:
    if args.json:
        return lambda m: None
    return lambda m: print(f"{prefix}: {m}", file=sys.stderr, flush=True)


def _api_env(tmp: Path) -> tuple[dict[str, str], int, str]:
    from services.launcher import free_port

    port = free_port()
    token = "reliability-token"
    return ({"HUMANAV_API__PORT": str(port), "HUMANAV_API__TOKEN": token, "HUMANAV_API__DATA_DIR": str(tmp / "api-data"),
             "HUMANAV_API__POSE_MAX_AGE_S": "0"}, port, token)  # fmt: skip


# ---------------------------------------------------------------------- fuzz
def run_fuzz(*, payloads: int, rate: float, seed: int = 0, with_api: bool = True, timeout: float = 120.0,
             log_dir: Path | None = None, say: Any = None) -> dict[str, Any]:  # fmt: skip
    """The fuzz run (used by the bench and tests/faults/test_fuzz.py)."""
    from services.harness import Harness
    from services.reliability import FIVE, Fuzzer, MissionRun, StatusBoard, count_rejections, make_plan

    say = say or (lambda m: None)
    services = list(FIVE) + (["api"] if with_api else [])
    with tempfile.TemporaryDirectory(prefix="humanav-fuzz-") as tmp_s:
        tmp = Path(tmp_s)
        api_env, _port, _token = _api_env(tmp)
        with Harness(env={"HUMANAV_LOG_LEVEL": "WARNING"}, log_dir=log_dir or tmp / "logs") as h:
            t0 = time.monotonic()
            plan = make_plan(h.keys, services, payloads, seed=seed)
            say(f"{plan.total} payloads on {len(plan.targets)} keys ({plan.bytes_total() / 1e6:.0f} MB) generated in "
                f"{time.monotonic() - t0:.1f} s; families {plan.families()}")  # fmt: skip
            board = StatusBoard(h.bus)
            run = MissionRun(h, log=say, start_delay_s=1.0)
            if with_api:
                run.spawn("api", api_env)
            run.open()
            if with_api:
                run.wait_alive(["api"], timeout=120)
            if run.wait_guiding(time.time(), timeout=30) is None:
                say("warning: not guiding before fuzzing")
            t_base = time.time()
            if not board.wait_fresh(services, after=t_base, timeout=10):
                raise CLIError("no fresh status from every service")
            baseline = {s: board.counters(s) for s in services}
            fz = Fuzzer(h.bus.session, plan, rate_hz=rate)
            say(f"fuzzing at ≤ {rate:.0f}/s, {run.remaining_m():.1f} m to the goal")
            fz.run()
            fuzz_s = fz.t_end - fz.t_start
            say(f"fuzzing done in {fuzz_s:.1f} s, {run.remaining_m():.1f} m to the goal; collecting counters")
            expected = plan.expected()
            got = count_rejections(board, baseline, expected)
            deadline = time.monotonic() + timeout
            while not run.goal_reached() and time.monotonic() < deadline:
                time.sleep(0.2)
            crashed = run.crashed()
            alive = set(h.alive(timeout=1.0))
            missing = [s for s in services if s not in alive]
            goal = run.goal_reached()
            bad = run.bad_commands_applied(fuzzed_motor_states=fz.sent.get(h.keys.motor_state, 0))
            events = run.events.snapshot()
    mismatch = {f"{s}/{c}": {"expected": expected[(s, c)], "counted": got[(s, c)]} for (s, c) in expected
                if got[(s, c)] != expected[(s, c)]}  # fmt: skip
    per_key = {t.key.split("/", 2)[2]: {"payloads": len(plan.payloads[t.key]), "subscribers": [s for s, _ in t.subscribers]}
               for t in plan.targets}  # fmt: skip
    return {
        "payloads": plan.total,
        "crashes": len(crashed) + len([m for m in missing if m not in crashed]),
        "counted": sum(got.values()),
        "expected": sum(expected.values()),
        "exact": not mismatch,
        "goal_reached": goal,
        "bad_commands_applied": bad,
        "collisions": sum(1 for e in events if e[1] == "collision"),
        "fuzz_seconds": round(fuzz_s, 2),
        "rate_hz": round(plan.total / fuzz_s, 1) if fuzz_s > 0 else None,
        "megabytes": round(plan.bytes_total() / 1e6, 1),
        "families": plan.families(),
        "keys": per_key,
        "query_error_replies": fz.query_errors,
        "query_no_reply": fz.query_no_reply,
        "mismatch": mismatch,
        "crashed": crashed,
        "not_alive": missing,
        "services": services,
    }


def bench_fuzz(args: argparse.Namespace) -> int:
    from services.launcher import LaunchError
    from services.reliability import ReliabilityError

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


# ---------------------------------------------------------------------- soak
def run_soak(*, seconds: float, log_dir: Path | None = None, say: Any = None, sample_s: float = 1.0,
             fuzz_hz: float = 20.0) -> dict[str, Any]:  # fmt: skip
    """Whole stack (router, five services, api) under continuous load for ``seconds``; RSS sampled every ``sample_s``.

    Load: the straight-push simulated walker (no scenario: it never arrives) guided along a 500 m straight
    mission (odometry → pose → window → confidence → command at 100 Hz), the API's status polled at 10 Hz
    plus one live event stream, one classify query per second and a trickle of malformed payloads."""
    import httpx

    from services.harness import Harness
    from services.reliability import FIVE, Fuzzer, RssSampler, StatusBoard, make_plan, straight_mission
    from shared.bus.messages import ClassifyRequest, MotorState, encode

    say = say or (lambda m: None)
    with_api = True
    services = list(FIVE) + (["api"] if with_api else [])
    env = {"HUMANAV_LOG_LEVEL": "WARNING", "HUMANAV_MOTOR__DRIVER": "sim", "HUMANAV_MAPS__ACTIVE": "cross",
           "HUMANAV_LOCALISER__INITIAL_POSE": "[0.0, 0.0, 0.0]", "HUMANAV_CONTROLLER__TRIGGER": "pose"}  # fmt: skip
    with tempfile.TemporaryDirectory(prefix="humanav-soak-") as tmp_s:
        tmp = Path(tmp_s)
        api_env, port, _token = _api_env(tmp)
        with Harness(env=env, log_dir=log_dir or tmp / "logs") as h:
            h.start(*FIVE, timeout=180)
            if with_api:
                h.start("api", env=api_env, timeout=180)
            states: list[tuple[int, int, int]] = []  # (seq, dropped_total, matched_total)
            h.bus.subscribe(h.keys.motor_state, MotorState, lambda m: states.append((m.seq, m.dropped_total, m.matched_total)))
            board = StatusBoard(h.bus)
            pub = h.bus.publisher(h.keys.mission, type(straight_mission(0, 0, 1, 0, "x")), drop=False)
            time.sleep(0.3)
            pub.put(straight_mission(0.0, 0.0, 500.0, 0.0, "soak", h.keys.robot_id))
            stop = threading.Event()
            stats = {"status_ok": 0, "status_err": 0, "sse_events": 0, "classify_ok": 0, "classify_err": 0}
            threads = []

            def poll() -> None:
                with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=10) as c:
                    while not stop.is_set():
                        try:
                            ok = c.get("/robots/walker1/status").status_code == 200
                        except httpx.HTTPError:
                            ok = False
                        stats["status_ok" if ok else "status_err"] += 1
                        stop.wait(0.1)

            def sse() -> None:
                while not stop.is_set():
                    with contextlib.suppress(httpx.HTTPError), httpx.stream(
                        "GET", f"http://127.0.0.1:{port}/robots/walker1/events", timeout=10
                    ) as r:
                        for line in r.iter_lines():
                            if line.startswith("event:"):
                                stats["sse_events"] += 1
                            if stop.is_set():
                                return
                    stop.wait(1.0)

            def classify() -> None:
                req = encode(ClassifyRequest(n=12, windows=[[0.0] * 60] * 8))
                while not stop.is_set():
                    try:
                        ok = bool(h.query(h.keys.classify, req, timeout=5))
                    except Exception:  # noqa: BLE001
                        ok = False
                    stats["classify_ok" if ok else "classify_err"] += 1
                    stop.wait(1.0)

            def fuzz() -> None:
                plan = make_plan(h.keys, [s for s in services if s != "classifier"], 2000, seed=7,
                                 weights={"bytes": 1, "shape": 1, "value": 1, "robot": 1})  # fmt: skip
                while not stop.is_set():
                    Fuzzer(h.bus.session, plan, rate_hz=fuzz_hz, stop=stop).run()

            for fn in ([poll, sse] if with_api else []) + [classify] + ([fuzz] if fuzz_hz > 0 else []):
                t = threading.Thread(target=fn, daemon=True)
                t.start()
                threads.append(t)
            sampler = RssSampler(lambda: {n: c.pid for n, c in h.stack.children.items() if c.alive()}, sample_s).start()
            say(f"soaking for {seconds / 60:.1f} min")
            t0 = time.monotonic()
            while time.monotonic() - t0 < seconds:
                time.sleep(min(10.0, seconds - (time.monotonic() - t0)) if seconds > time.monotonic() - t0 else 0)
                el = time.monotonic() - t0
                rss = {n: round(v[-1][1] / 2**20, 1) for n, v in sampler.samples.items() if v}
                say(f"t={el:.0f} s rss MB {rss}")
            sampler.stop()
            stop.set()
            crashed = [n for n, c in h.stack.children.items() if not c.alive()]
            alive = set(h.alive(timeout=1.0))
            counters = {s: board.counters(s) for s in services}
            for t in threads:
                t.join(3)
    from services.reliability import rss_growth

    growth = {n: rss_growth(v) for n, v in sampler.samples.items()}
    seqs = [s[0] for s in states]
    gaps = sum(max(0, b - a - 1) for a, b in zip(seqs, seqs[1:], strict=False))
    worst = max((g["growth_pct"] for g in growth.values() if g["growth_pct"] is not None), default=None)
    return {
        "seconds": round(seconds, 1),
        "rss": growth,
        "max_growth_pct": worst,
        "crashes": len(crashed) + len([s for s in services if s not in alive and s not in crashed]),
        "crashed": crashed,
        "loop_dropped": (states[-1][1] - states[0][1]) if len(states) > 1 else None,
        "loop_matched": (states[-1][2] - states[0][2]) if len(states) > 1 else None,
        "motor_states": len(states),
        "motor_state_gaps": gaps,
        "load": stats,
        "errors": {s: {k: v for k, v in c.items() if k.startswith("errors.")} for s, c in counters.items()},
        "overruns": {s: c.get("overruns.tick", 0) for s, c in counters.items()},
    }


def bench_soak(args: argparse.Namespace) -> int:
    from services.launcher import LaunchError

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


# ---------------------------------------------------------------------- load
def run_load(*, clients: int, seconds: float, destination_every: int, log_dir: Path | None = None,
             say: Any = None) -> dict[str, Any]:  # fmt: skip
    import httpx

    from services.harness import Harness
    from services.reliability import api_load
    from shared.bus.messages import Pose

    say = say or (lambda m: None)
    with tempfile.TemporaryDirectory(prefix="humanav-load-") as tmp_s:
        tmp = Path(tmp_s)
        api_env, port, token = _api_env(tmp)
        with Harness(env={"HUMANAV_LOG_LEVEL": "WARNING", **api_env}, log_dir=log_dir or tmp / "logs") as h:
            h.start("api", timeout=180)
            stop = threading.Event()

            def poses() -> None:
                seq = 0
                while not stop.is_set():
                    h.publish(h.keys.pose, Pose(seq=seq, x_m=2.0, y_m=10.0, theta_rad=0.0))
                    seq += 1
                    stop.wait(0.1)

            t = threading.Thread(target=poses, daemon=True)
            t.start()
            base = f"http://127.0.0.1:{port}"
            dest_note = None
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline:
                if httpx.get(f"{base}/robots/walker1/status", timeout=10).json().get("pose"):
                    break
                time.sleep(0.1)
            if destination_every:
                r = httpx.post(f"{base}/robots/walker1/destination", json={"place": "east", "map_id": "cross"},
                               headers={"Authorization": f"Bearer {token}"}, timeout=60)  # fmt: skip
                if r.status_code != 201:
                    dest_note = f"warm-up destination failed: {r.status_code} {r.text[:300]}"
                    say(dest_note)
            say(f"{clients} clients for {seconds:.0f} s")
            res = api_load(base, token, clients=clients, seconds=seconds, destination_every=destination_every)
            stop.set()
            t.join(2)
            res["api_alive"] = h.child("api").alive()
    res["destination_warmup"] = dest_note or "ok"
    return res


def bench_load(args: argparse.Namespace) -> int:
    from services.launcher import LaunchError

    if args.clients < 1 or args.seconds <= 0:
        raise CLIError("--clients must be ≥ 1 and --seconds > 0")
    try:
        res = run_load(clients=args.clients, seconds=args.seconds, destination_every=args.destination_every,
                       log_dir=Path(args.logs) if args.logs else None, say=_say(args, "load"))  # fmt: skip
    except LaunchError as exc:
        raise CLIError(str(exc)) from exc
    print(json.dumps(res))
    return 0 if res["errors"] == 0 and res["api_alive"] else 1


# ---------------------------------------------------------------------- data safety
def bench_datasafety(args: argparse.Namespace) -> int:
    from services.launcher import LaunchError
    from services.reliability import ReliabilityError, api_kill_trials, build_kill_trials, summarise_datasafety

    if args.trials < 1:
        raise CLIError("--trials must be at least 1")
    say = _say(args, "datasafety")
    api = build = None
    try:
        with tempfile.TemporaryDirectory(prefix="humanav-datasafety-") as tmp:
            if args.only in (None, "api"):
                api = api_kill_trials(args.trials, seed=args.seed, tmp=Path(tmp) / "api", log=say)
            if args.only in (None, "build"):
                build = build_kill_trials(args.trials, seed=args.seed, tmp=Path(tmp) / "build", log=say)
    except (LaunchError, ReliabilityError) as exc:
        raise CLIError(str(exc)) from exc
    res = summarise_datasafety(api, build)
    res["trials"] = args.trials
    print(json.dumps(res))
    return 0 if res["consistent"] else 1
