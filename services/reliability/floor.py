"""The raw-zenoh floor of the control chain (``humanav bench loop`` runs it in the same run): three plain Python
zenoh processes relay a ~200 B msgpack payload odometry → pose → steering → back to the first, at the bench's
rate, in the topology of the stack under test: ``router`` (every process a client of one router) or ``peer``
(every process a peer on its own loopback port, linked directly, the router only for discovery). Same DROP
congestion control and express publishers as the services; no humanav code on the path (no pydantic, no
guidance): what is left of the stack's latency above this is ours.

With ``--realtime`` every process runs SCHED_FIFO, as the stack does with ``bus.realtime``.

The floor of ``humanav bench replay`` is here too (``pace``): one plain zenoh process publishes a schedule of
(offset, key, payload) at its times — sleep, then spin the last 1.5 ms, or under SCHED_FIFO sleep alone — through
the same router as the replay it is compared with, to a plain receiver like the replay's (``listen``, which prints
each arrival's monotonic time): what is left of the replay's spacing error above it is ours.

    python -m services.reliability.floor end|relay --in KEY --out KEY --mode client|peer --connect EP [--listen EP]
    python -m services.reliability.floor pace --schedule FILE --connect EP [--realtime]
    python -m services.reliability.floor listen --in KEYEXPR --count N --connect EP [--realtime]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

from services.reliability.common import ReliabilityError

#: the chain's hops: source key → relayed key (odometry → localiser → pose → controller → steering → bridge)
HOPS = (("floor/odometry", "floor/pose"), ("floor/pose", "floor/steering"))
PAD = 160  # bytes of padding: the payload is ~200 B of msgpack, like an Odometry / Pose / SteeringCommand


def _session(mode: str, connect: str, listen: str | None) -> Any:
    import zenoh

    cfg = {"mode": mode, "connect": {"endpoints": [connect]}, "listen": {"endpoints": [listen] if listen else []},
           "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": True}}}  # fmt: skip
    return zenoh.open(zenoh.Config.from_json5(json.dumps(cfg)))


def _publisher(session: Any, key: str) -> Any:
    import zenoh

    return session.declare_publisher(key, congestion_control=zenoh.CongestionControl.DROP, express=True)


def run_relay(args: argparse.Namespace) -> int:
    """Subscribe ``--in``, decode, re-encode and put on ``--out`` (a localiser / controller with no work) until
    stdin closes."""
    import msgpack

    _realtime(args.realtime)
    session = _session(args.mode, args.connect, args.listen)
    try:
        pub = _publisher(session, args.out)

        def on(sample: Any) -> None:
            msg = msgpack.unpackb(sample.payload.to_bytes())
            pub.put(msgpack.packb(msg))

        session.declare_subscriber(getattr(args, "in"), on)
        print("ready", flush=True)
        sys.stdin.read()  # the parent closes stdin to stop us
    finally:
        session.close()
    return 0


def run_end(args: argparse.Namespace) -> int:
    """Put ``--out`` at ``--rate`` for ``--seconds`` after ``--warmup``, receive ``--in`` and print the
    round-trip latencies (ms) and the count of payloads never answered as JSON."""
    import msgpack

    _realtime(args.realtime)
    session = _session(args.mode, args.connect, args.listen)
    sent: dict[int, int] = {}
    lat: list[float] = []
    lock = threading.Lock()
    try:
        pub = _publisher(session, args.out)

        def on(sample: Any) -> None:
            now = time.perf_counter_ns()
            msg = msgpack.unpackb(sample.payload.to_bytes())
            with lock:
                t = sent.pop(msg["seq"], None)
                if t is not None and msg["seq"] >= 0:
                    lat.append((now - t) / 1e6)

        session.declare_subscriber(getattr(args, "in"), on)
        deadline = time.monotonic() + 30
        while args.mode == "peer" and len(list(session.info.peers_zid())) < len(HOPS):  # the direct links
            if time.monotonic() > deadline:
                raise SystemExit("floor: the relays' peer links never came up")
            time.sleep(0.02)
        # wait for the chain: probes until one comes back (routes exist), then the measured stream
        probe, deadline = -1, time.monotonic() + 30
        while True:
            with lock:
                sent[probe] = time.perf_counter_ns()
            pub.put(msgpack.packb({"seq": probe, "robot_id": "floor", "stamp_s": time.time(), "pad": b"x" * PAD}))
            time.sleep(0.05)
            with lock:
                if probe not in sent:
                    break
            if time.monotonic() > deadline:
                raise SystemExit("floor: the relay chain never answered")
            probe -= 1
        period = 1.0 / args.rate
        seq, n_warm = 0, int(args.warmup * args.rate)
        total = n_warm + int(args.seconds * args.rate)
        t_next = time.perf_counter()
        while seq < total:
            with lock:
                sent[seq] = time.perf_counter_ns()
                if seq == n_warm:
                    lat.clear()
            pub.put(msgpack.packb({"seq": seq, "robot_id": "floor", "stamp_s": time.time(), "pad": b"x" * PAD}))
            seq += 1
            t_next += period
            time.sleep(max(0.0, t_next - time.perf_counter()))
        time.sleep(0.2)  # the last answers
        with lock:
            dropped = sum(1 for s in sent if s >= n_warm)
            print(json.dumps({"latencies_ms": lat, "dropped": dropped, "sent": total - n_warm}), flush=True)
    finally:
        session.close()
    return 0


def _realtime(on: bool) -> bool:
    """SCHED_FIFO for this process before its session opens (its threads inherit it); False without the privilege."""
    if not on:
        return False
    import os

    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
        return True
    except (AttributeError, OSError):
        return False


def run_listen(args: argparse.Namespace) -> int:
    """Receive ``--in`` until ``--count`` samples (or stdin closes, or 120 s); print the arrival of each,
    ``[[perf_counter_ns, key], …]`` (CLOCK_MONOTONIC: comparable with other processes') as JSON."""
    rt = _realtime(args.realtime)
    session = _session("client", args.connect, None)
    rx: list[tuple[int, str]] = []
    done = threading.Event()

    def on(sample: Any) -> None:
        rx.append((time.perf_counter_ns(), str(sample.key_expr)))
        if len(rx) >= args.count:
            done.set()

    try:
        session.declare_subscriber(getattr(args, "in"), on)
        print(f"ready{' realtime' if rt else ''}", flush=True)
        threading.Thread(target=lambda: (sys.stdin.read(), done.set()), daemon=True).start()
        done.wait(120)
    finally:
        session.close()
    print(json.dumps(rx[: args.count]), flush=True)
    return 0


def run_pace(args: argparse.Namespace) -> int:
    """Publish the msgpack schedule ``--schedule`` ([offset_ns, key, payload] in order) at its times, BLOCK and
    express like ``humanav replay``; print ``{"sent", "late_p99_ms"}`` as JSON."""
    import msgpack
    import zenoh

    with open(args.schedule, "rb") as fh:
        schedule = msgpack.unpackb(fh.read())
    spin = 0.0 if _realtime(args.realtime) else 0.0015  # real-time: a sleep wakes on time, no spin needed
    session = _session("client", args.connect, None)
    late: list[float] = []
    try:
        pubs = {key: session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK, express=True)
                for key in {k for _o, k, _d in schedule}}  # fmt: skip
        time.sleep(0.5)  # the subscriber's routes
        t0 = time.perf_counter() + 0.005
        for off, key, data in schedule:
            target = t0 + off / 1e9
            while True:
                rem = target - time.perf_counter()
                if rem <= 0:
                    break
                if rem > spin + 0.0005:
                    time.sleep(rem - spin)
                elif spin <= 0:
                    time.sleep(rem)
            pubs[key].put(data)
            late.append((time.perf_counter() - target) * 1e3)
        late.sort()
        print(json.dumps({"sent": len(late), "late_p99_ms": round(late[int(0.99 * (len(late) - 1))], 4) if late else None}),
              flush=True)  # fmt: skip
    finally:
        session.close()
    return 0


def raw_chain(endpoint: str, *, topology: str, seconds: float, rate_hz: float, warmup_s: float = 1.0,
              free_port: Callable[[], int], realtime: bool = False) -> dict[str, Any]:  # fmt: skip
    """Run the three-process raw chain against the router at ``endpoint`` (each process on SCHED_FIFO with
    ``realtime``); latencies (ms), dropped, sent."""
    mode = "peer" if topology == "peer" else "client"

    def argv(role: str, key_in: str, key_out: str) -> list[str]:
        a = [sys.executable, "-m", "services.reliability.floor", role, "--in", key_in, "--out", key_out, "--mode", mode,
             "--connect", endpoint, "--rate", str(rate_hz), "--seconds", str(seconds), "--warmup", str(warmup_s),
             *(["--realtime"] if realtime else [])]  # fmt: skip
        if mode == "peer":
            a += ["--listen", f"tcp/127.0.0.1:{free_port()}"]
        return a

    relays = [subprocess.Popen(argv("relay", i, o), stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
              for i, o in HOPS]  # fmt: skip
    try:
        for r in relays:
            assert r.stdout is not None
            if r.stdout.readline().strip() != b"ready":
                raise ReliabilityError(f"floor relay did not start: {r.stderr.read().decode() if r.stderr else ''}")
        end = subprocess.run(argv("end", HOPS[-1][1], HOPS[0][0]), capture_output=True, text=True,
                             timeout=seconds + warmup_s + 60)  # fmt: skip
        if end.returncode != 0 or not end.stdout.strip():
            raise ReliabilityError(f"floor chain failed: {end.stderr.strip()[-800:]}")
        return dict(json.loads(end.stdout.strip().splitlines()[-1]))
    finally:
        for r in relays:
            if r.stdin is not None:
                r.stdin.close()
        for r in relays:
            try:
                r.wait(10)
            except subprocess.TimeoutExpired:
                r.kill()
                r.wait(5)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m services.reliability.floor")
    p.add_argument("role", choices=("end", "relay", "pace", "listen"))
    p.add_argument("--in", default=None)
    p.add_argument("--out", default=None)
    p.add_argument("--schedule", default=None, help="pace: msgpack [[offset_ns, key, payload], …]")
    p.add_argument("--realtime", action="store_true",
                   help="SCHED_FIFO before the session opens (bus.realtime, `humanav replay --realtime`)")
    p.add_argument("--count", type=int, default=0, help="listen: samples to wait for")
    p.add_argument("--mode", choices=("client", "peer"), default="client")
    p.add_argument("--connect", required=True)
    p.add_argument("--listen", default=None)
    p.add_argument("--rate", type=float, default=100.0)
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--warmup", type=float, default=1.0)
    args = p.parse_args(argv)
    if args.role == "pace":
        if not args.schedule:
            p.error("pace needs --schedule")
        return run_pace(args)
    if args.role == "listen":
        if not getattr(args, "in") or args.count <= 0:
            p.error("listen needs --in and --count > 0")
        return run_listen(args)
    if not (getattr(args, "in") and args.out):
        p.error(f"{args.role} needs --in and --out")
    return run_end(args) if args.role == "end" else run_relay(args)


if __name__ == "__main__":
    sys.exit(main())
