"""Recording and replay as the project uses them: the replay regression and the recorder benchmarks.

- :func:`record_run`: a simulated mission (cross map, ``diligent`` person, west arm → east arm) through the
  real processes with the recorder on; the walker waits (``start_file``) until the initial pose (an
  InitialPose on the bus, as ``POST /robots/{id}/pose`` sends it) and the mission are in. Returns the file.
- :func:`replay_run`: the recording's sensor and command inputs (odometry, wheels, markers, the initial
  pose, the mission) replayed by ``humanav replay`` at rate 1 into fresh localiser, reconstructor,
  classifier and controller processes; what they publish is collected.
- :func:`compare`: the replay's poses, confidences and steering against the recording's, matched by the
  odometry sample they were computed from (``odom_seq``).
- benchmarks: :func:`writer_throughput` (the recorder's core, in process), :func:`bus_throughput` (a
  publisher process → router → recorder process), :func:`loop_with_and_without_recorder` (``bench loop``
  alternating without and with the recorder, same run), :func:`replay_timing` (received spacing vs
  recorded spacing at rate 1).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from services.reliability.common import ReliabilityError

START = (2.0, 10.0, 0.0)  # cross map, west arm, heading east
GOAL = (18.0, 10.0)  # east arm
GUIDANCE = ("localiser", "reconstructor", "classifier", "controller")
REPLAYED = ("odometry", "wheels", "markers", "pose/initial", "mission", "mission/cancel")


def _say(say: Callable[[str], None] | None) -> Callable[[str], None]:
    return say or (lambda m: None)


# ---------------------------------------------------------------------- the replay regression
def record_run(out_dir: Path, *, walk_to_x: float = 10.0, timeout: float = 90.0, log_dir: Path | None = None,
               say: Callable[[str], None] | None = None) -> Path:  # fmt: skip
    """Record a simulated mission until the person has walked past ``walk_to_x``; the recording's path."""
    from services.harness import Harness, wait_until
    from shared.bus.messages import ControllerDiagnostics, InitialPose, PersonState, Pose
    from shared.guidance.missions import bench_mission
    from shared.maps.loading import load_map

    say = _say(say)
    rec_dir = out_dir / "recordings"
    go = out_dir / "go"
    scenario = {"map": "cross", "start": list(START), "goal": list(GOAL), "profile": "diligent", "start_file": str(go)}
    env = {"HUMANAV_MAPS__ACTIVE": "cross", "HUMANAV_MOTOR__DRIVER": "sim", "HUMANAV_SIM__SCENARIO": json.dumps(scenario),
           "HUMANAV_RECORD__DIR": str(rec_dir), "HUMANAV_LOG_LEVEL": "WARNING"}  # fmt: skip
    with Harness(env=env, log_dir=log_dir) as h:
        h.start("recorder", timeout=60)
        h.start("motor-bridge", *GUIDANCE, timeout=120)
        truth = h.collect(h.keys.sim_person, PersonState)
        # the pose, then the mission, as a user would send them; the recorder sees both
        poses = h.collect(h.keys.pose, Pose)
        h.publish(h.keys.initial_pose, InitialPose(x_m=START[0], y_m=START[1], theta_rad=START[2], source="test"))
        poses.wait_for(lambda p: p.epoch == 1, timeout=20)
        mission, fallback = bench_mission(load_map("cross"), START[:2], GOAL, mission_id="replay-test",
                                          robot_id=h.keys.robot_id, theta0=START[2])  # fmt: skip
        if fallback:
            raise ReliabilityError(f"no behavioural-map route for the replay run: {fallback}")
        diags = h.collect(h.keys.controller_diag, ControllerDiagnostics)
        if not wait_until(lambda: (h.publish(h.keys.mission, mission) or True) and any(
                d.mission_id == mission.mission_id for d in diags.messages), timeout=20, interval=0.2):  # fmt: skip
            raise ReliabilityError("the controller never took the mission")
        go.touch()
        say(f"record: walking from x = {START[0]} to x > {walk_to_x}")
        truth.wait_for(lambda p: p.x_m > walk_to_x, timeout=timeout)
        if h.stack.stop("recorder") != 0:  # SIGTERM: the file is finished before the others stop
            raise ReliabilityError("the recorder did not stop cleanly")
    files = sorted(rec_dir.glob("walker1-*.mcap"))
    if len(files) != 1:
        raise ReliabilityError(f"expected one recording in {rec_dir}, found {len(files)}")
    return files[0]


def wait_subscribed(h: Any, keys: Sequence[str], timeout: float = 20.0) -> None:
    """Until the harness's session knows a subscriber of every key (a put now is delivered)."""
    from services.harness import wait_until

    for key in keys:
        probe = h.bus.session.declare_publisher(key)
        try:
            if not wait_until(lambda p=probe: p.matching_status.matching, timeout):
                raise ReliabilityError(f"no subscriber of {key} within {timeout} s")
        finally:
            probe.undeclare()


def replay_run(recording: Path, *, rate: float = 1.0, keys: Sequence[str] = REPLAYED, log_dir: Path | None = None,
               say: Callable[[str], None] | None = None) -> tuple[dict[str, list[Any]], dict[str, Any]]:  # fmt: skip
    """Replay the recording's inputs (``keys``) with ``humanav replay`` into fresh guidance processes; their
    outputs (poses, confidences, steering) and the replay's own summary."""
    from services.harness import Harness
    from shared.bus.mcap_io import load_recording
    from shared.bus.messages import Confidence, Odometry, Pose, SteeringCommand, decode

    say = _say(say)
    last_odom = max(decode(m.data, Odometry).seq for m in load_recording(recording)[1] if m.key.endswith("/odometry"))
    env = {"HUMANAV_MAPS__ACTIVE": "cross", "HUMANAV_LOG_LEVEL": "WARNING"}
    with Harness(env=env, log_dir=log_dir) as h:
        h.start(*GUIDANCE, timeout=120)
        poses = h.collect(h.keys.pose, Pose)
        confs = h.collect(h.keys.confidence, Confidence)
        cmds = h.collect(h.keys.steering, SteeringCommand)
        wait_subscribed(h, [h.keys.odometry, h.keys.wheels, h.keys.markers, h.keys.initial_pose, h.keys.mission])
        say(f"replay: {recording.name} at rate {rate:g} into fresh {', '.join(GUIDANCE)}")
        cmd = [sys.executable, "-m", "services.cli", "replay", str(recording), "--rate", str(rate), "--keys",
               ",".join(keys), "--json"]  # fmt: skip
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=600,
                             env={**os.environ, **h.stack.env_for()})  # fmt: skip
        if out.returncode != 0:
            raise ReliabilityError(f"humanav replay failed ({out.returncode}): {out.stderr[-2000:]}")
        summary = json.loads(out.stdout.strip().splitlines()[-1])
        poses.wait_for(lambda p: p.odom_seq >= last_odom, timeout=20)
        cmds.wait_for(lambda c: c.odom_seq >= last_odom, timeout=20)
        return {"pose": poses.messages, "confidence": confs.messages, "steering": cmds.messages}, summary


def compare(recorded: dict[str, list[Any]], replayed: dict[str, list[Any]], *, s_tolerance_m: float = 0.05) -> dict[str, Any]:
    """How closely the replay reproduced the run. Poses and steering are matched by the odometry sample they
    were computed from (``odom_seq``); confidences by the arc length of their window's end (``s_m``, nearest
    within ``s_tolerance_m``): a pose the original reconstructor did not get (dropped in transit) moves
    which later poses complete a window, not the path. Per output: counts, matched, differences (max, p99,
    p50 of the largest field difference), and for confidences the agreement of the most probable class."""
    import numpy as np

    def by_seq(msgs: list[Any]) -> dict[int, Any]:
        out: dict[int, Any] = {}
        for m in msgs:
            if m.odom_seq >= 0:
                out.setdefault(m.odom_seq, m)  # the first output for a sample (a tick may repeat one)
        return out

    def stats(per: Any) -> dict[str, Any]:
        return {"max": round(float(per.max()), 9) if len(per) else None,
                "p99": round(float(np.percentile(per, 99)), 9) if len(per) else None,
                "p50": round(float(np.percentile(per, 50)), 9) if len(per) else None}  # fmt: skip

    res: dict[str, Any] = {}
    for name, keys in (("pose", ("x_m", "y_m", "theta_rad")), ("steering", ("torque_left_nm", "torque_right_nm"))):
        a, b = by_seq(recorded[name]), by_seq(replayed[name])
        common = sorted(set(a) & set(b))
        per = np.array([max(abs(getattr(a[s], k) - getattr(b[s], k)) for k in keys) for s in common])
        res[name] = {"recorded": len(a), "replayed": len(b), "matched": len(common), **stats(per)}
        if name == "steering":
            res[name]["mode_agreement"] = round(sum(a[s].mode == b[s].mode for s in common) / len(common), 4) if common else None
    ca = [c for c in recorded["confidence"]]
    cb = sorted(replayed["confidence"], key=lambda c: c.s_m)
    sb = np.array([c.s_m for c in cb])
    pairs = []
    for c in ca:
        if not len(sb):
            break
        i = int(np.argmin(np.abs(sb - c.s_m)))
        if abs(sb[i] - c.s_m) <= s_tolerance_m:
            pairs.append((c, cb[i]))
    keys = ("p_left", "p_right", "p_straight")
    per = np.array([max(abs(getattr(x, k) - getattr(y, k)) for k in keys) for x, y in pairs])
    same = sum(max(keys, key=lambda k: getattr(x, k)) == max(keys, key=lambda k: getattr(y, k)) for x, y in pairs)
    ds = np.array([abs(x.s_m - y.s_m) for x, y in pairs])
    res["confidence"] = {"recorded": len(ca), "replayed": len(cb), "matched": len(pairs), **stats(per),
                         "class_agreement": round(same / len(pairs), 4) if pairs else None,
                         "max_ds_m": round(float(ds.max()), 4) if len(ds) else None}  # fmt: skip
    return res


def recorded_outputs(recording: Path) -> dict[str, list[Any]]:
    from shared.bus.keys import Keys
    from shared.bus.mcap_io import load_recording
    from shared.bus.messages import Confidence, Pose, SteeringCommand, decode

    k = Keys("walker1")
    want = {k.pose: ("pose", Pose), k.confidence: ("confidence", Confidence), k.steering: ("steering", SteeringCommand)}
    out: dict[str, list[Any]] = {"pose": [], "confidence": [], "steering": []}
    for m in load_recording(recording)[1]:
        if m.key in want:
            name, model = want[m.key]
            out[name].append(decode(m.data, model))
    return out


# ---------------------------------------------------------------------- benchmarks
def _payload_mix() -> list[tuple[str, bytes]]:
    """One 100 Hz tick of the stack's traffic (the keys and messages the recorder sees most)."""
    from shared.bus import messages as M
    from shared.bus.fuzzing import example
    from shared.bus.keys import Keys

    k = Keys("walker1")
    pairs = [(k.odometry, M.Odometry), (k.wheels, M.WheelState), (k.motor_state, M.MotorState), (k.pose, M.Pose),
             (k.steering, M.SteeringCommand), (k.controller_diag, M.ControllerDiagnostics), (k.sim_person, M.PersonState),
             (k.heartbeat("controller"), M.Heartbeat)]  # fmt: skip
    return [(key, M.encode(example(model))) for key, model in pairs]


def writer_throughput(messages: int = 200_000, *, compression: str = "zstd") -> dict[str, Any]:
    """The recorder's core alone: ``messages`` samples (the stack's mix) offered at once, written to MCAP;
    samples/s from the first offer to the last written (drops: none, the queue holds them all)."""
    from services.harness import wait_until
    from shared.bus.recorder import RecorderCore
    from shared.settings import RecordSettings

    mix = _payload_mix()
    with tempfile.TemporaryDirectory(prefix="humanav-bench-record-") as d:
        cfg = RecordSettings(queue_max=messages + 10, compression=compression, snapshot_s=30.0)
        core = RecorderCore(cfg, d, "walker1").start()
        t0 = time.perf_counter()
        t_ns = time.time_ns()
        for i in range(messages):
            key, data = mix[i % len(mix)]
            core.offer(key, data, t_ns + i * 1000)
        t_offered = time.perf_counter()
        if not wait_until(lambda: core.written >= messages, timeout=600, interval=0.005):
            raise ReliabilityError(f"the recorder wrote {core.written} of {messages} samples in 600 s")
        t1 = time.perf_counter()
        core.stop()
        size = sum(p.stat().st_size for p in Path(d).glob("*.mcap"))
    return {"messages": messages, "seconds": round(t1 - t0, 3), "messages_per_s": round(messages / (t1 - t0)),
            "offer_us": round((t_offered - t0) / messages * 1e6, 3), "dropped": core.dropped, "file_bytes": size,
            "bytes_per_message": round(size / messages, 1), "compression": compression}  # fmt: skip


# a subscriber that does nothing but count (zenoh and msgpack only): the bus's own ceiling on this machine
_NULL_SUBSCRIBER = r"""
import json, sys, threading, zenoh
endpoint, key = sys.argv[1:3]
c = zenoh.Config()
c.insert_json5("mode", '"client"'); c.insert_json5("connect/endpoints", json.dumps([endpoint]))
c.insert_json5("listen/endpoints", "[]"); c.insert_json5("scouting/multicast/enabled", "false")
s = zenoh.open(c)
n = [0]
sub = s.declare_subscriber(key, lambda smp: n.__setitem__(0, n[0] + 1))
print("ready", flush=True)
sys.stdin.readline()
print(n[0], flush=True)
sub.undeclare()
s.close()
"""


def _publish(pubs: dict[str, Any], mix: list[tuple[str, bytes]], rate: float, seconds: float) -> tuple[int, float]:
    n = 0
    t0 = time.perf_counter()
    period = 1.0 / rate
    while True:
        now = time.perf_counter()
        if now - t0 >= seconds:
            break
        due = int((now - t0) / period) + 1
        while n < due:
            key, data = mix[n % len(mix)]
            pubs[key].put(data)
            n += 1
    return n, time.perf_counter() - t0


def bus_throughput(*, seconds: float = 5.0, rate: float = 30_000.0, nice: int | None = None,
                   say: Callable[[str], None] | None = None) -> dict[str, Any]:  # fmt: skip
    """Through the bus: this process publishes the stack's mix at ``rate`` samples/s for ``seconds`` (express
    puts, DROP congestion control, as the services do) to a recorder process; what reached the recorder,
    what it dropped, what is in its file. Then the same to a subscriber process that only counts (zenoh
    alone): what the bus itself delivers to one Python subscriber on this machine."""
    from services.harness import Harness
    from shared.bus.mcap_io import load_recording
    from shared.bus.messages import ServiceStatus

    say = _say(say)
    mix = _payload_mix()
    with tempfile.TemporaryDirectory(prefix="humanav-bench-record-") as d:
        env = {"HUMANAV_RECORD__DIR": d, "HUMANAV_LOG_LEVEL": "WARNING"}
        if nice is not None:
            env["HUMANAV_RECORD__NICE"] = str(nice)
        with Harness(env=env) as h:
            h.start("recorder", timeout=60)
            assert h.bus is not None
            wait_subscribed(h, [key for key, _ in mix])
            import zenoh

            pubs = {key: h.bus.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.DROP, express=True)
                    for key, _ in mix}  # fmt: skip
            statuses = h.collect(h.keys.status("recorder"), ServiceStatus)
            say(f"bench record: {rate:g} samples/s for {seconds:g} s through the bus")
            n, t_pub = _publish(pubs, mix, rate, seconds)
            t0 = time.perf_counter() - t_pub
            done = statuses.wait_for(lambda s: s.counters.get("recorded", 0) + s.counters.get("dropped", 0) >= n
                                     or time.perf_counter() - t0 > seconds + 20, timeout=seconds + 30)  # fmt: skip
            h.stack.stop("recorder")
            recorded = done.counters.get("recorded", 0)
            dropped = done.counters.get("dropped", 0)
            # the same traffic to a subscriber that only counts
            null = subprocess.Popen([sys.executable, "-c", _NULL_SUBSCRIBER, h.endpoint, f"humanav/{h.keys.robot_id}/**"],
                                    stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)  # fmt: skip
            assert null.stdin is not None and null.stdout is not None
            null.stdout.readline()
            wait_subscribed(h, [key for key, _ in mix])
            n_null, t_null = _publish(pubs, mix, rate, seconds)
            time.sleep(1.0)  # let the last samples land before asking for the count
            null.stdin.write("\n")
            null.stdin.flush()
            got_null = int(null.stdout.readline())
            null.wait(10)
            for p in pubs.values():
                p.undeclare()
        files = sorted(Path(d).glob("walker1-*.mcap"))
        in_file = sum(1 for f in files for m in load_recording(f)[1] if m.key in pubs)
    # recorded counts every sample (the services' heartbeats and statuses too); in_file only the bench's traffic
    return {"published": n, "publish_rate": round(n / t_pub), "seconds": round(t_pub, 3), "recorded_all_keys": recorded,
            "dropped_by_recorder": dropped, "lost_in_transit": max(0, n - in_file - dropped), "in_file": in_file,
            "written_per_s": round(in_file / t_pub), "recorder_nice": nice,
            "null_subscriber": {"published": n_null, "received": got_null, "received_per_s": round(got_null / t_null)}}


def _latencies(states: list[Any]) -> tuple[list[float], int]:
    lat = [m.cmd_latency_ms for m in states if m.cmd_latency_ms >= 0]
    dropped = int(states[-1].dropped_total - states[0].dropped_total) if len(states) > 1 else 0
    return lat, dropped


def loop_with_and_without_recorder(*, seconds: float = 10.0, rounds: int = 2, rate_hz: float = 100.0,
                                   say: Callable[[str], None] | None = None) -> dict[str, Any]:  # fmt: skip
    """``bench loop``'s latency (odometry published → command received, as the motor bridge measures it)
    in alternating phases without and with the recorder recording everything, on one stack during one
    mission: rounds × (without, with), each ``seconds`` long; the recorder is started (and stopped) between
    phases and measured only once alive."""
    import numpy as np

    from services.harness import Harness
    from services.reliability.common import ONLINE
    from shared.bus.messages import MotorState
    from shared.guidance.missions import bench_mission
    from shared.maps.loading import load_map

    say = _say(say)
    start, goal = (1.0, 10.0, 0.0), (10.0, 18.5)  # west arm → north arm: long enough for every phase
    env = {"HUMANAV_MOTOR__DRIVER": "sim", "HUMANAV_MOTOR__RATE_HZ": str(rate_hz), "HUMANAV_CONTROLLER__TRIGGER": "pose",
           "HUMANAV_MAPS__ACTIVE": "cross", "HUMANAV_LOCALISER__INITIAL_POSE": json.dumps(list(start)),
           "HUMANAV_SIM__SCENARIO": json.dumps({"map": "cross", "start": list(start), "goal": list(goal),
                                                "profile": "diligent", "yielding": 1.0}),
           "HUMANAV_LOG_LEVEL": "WARNING"}  # fmt: skip
    phases: list[dict[str, Any]] = []
    pooled: dict[str, list[float]] = {"without": [], "with": []}
    with tempfile.TemporaryDirectory(prefix="humanav-bench-record-loop-") as d, Harness(env=env) as h:
        h.start(*ONLINE, timeout=120)
        states = h.collect(h.keys.motor_state, MotorState)
        mission, fallback = bench_mission(load_map("cross"), start[:2], goal, mission_id="bench", robot_id=h.keys.robot_id,
                                          theta0=start[2])  # fmt: skip
        h.publish(h.keys.mission, mission)
        states.wait_for(lambda m: m.cmd_latency_ms >= 0, timeout=30)
        time.sleep(2.0)  # warm-up, as bench loop
        for r in range(rounds):
            for which in ("without", "with"):
                if which == "with":
                    h.start("recorder", env={"HUMANAV_RECORD__DIR": d}, timeout=60)
                n0 = len(states.messages)
                t0 = time.monotonic()
                time.sleep(seconds)
                t1 = time.monotonic()
                window = states.messages[n0:]
                recorded = None
                if which == "with":
                    st = h.status("recorder")
                    recorded = {k: st.counters.get(k, 0) for k in ("recorded", "dropped")}
                    h.stack.stop("recorder")
                lat, dropped = _latencies(window)
                pooled[which] += lat
                a = np.array(lat) if lat else np.zeros(1)
                phases.append({"round": r, "recorder": which == "with", "p50_ms": round(float(np.percentile(a, 50)), 3),
                               "p99_ms": round(float(np.percentile(a, 99)), 3), "max_ms": round(float(a.max()), 3),
                               "samples": len(window), "rate_hz": round(len(window) / (t1 - t0), 2), "dropped": dropped,
                               "recorder_counters": recorded})  # fmt: skip
                say(f"loop {which} recorder: p99 {phases[-1]['p99_ms']} ms ({len(lat)} commands)")
    out: dict[str, Any] = {"phases": phases, "seconds": seconds, "rounds": rounds, "fallback_mission": fallback}
    for which, lat in pooled.items():
        a = np.array(lat) if lat else np.zeros(1)
        out[which] = {"p50_ms": round(float(np.percentile(a, 50)), 3), "p99_ms": round(float(np.percentile(a, 99)), 3),
                      "max_ms": round(float(a.max()), 3), "commands": len(lat)}  # fmt: skip
    out["p99_difference_ms"] = round(out["with"]["p99_ms"] - out["without"]["p99_ms"], 3)
    return out


def synthetic_recording(path: Path, seconds: float = 20.0, seed: int = 0) -> int:
    """A recording with the stack's rhythm (odometry and wheels at 100 Hz with 0.2 ms jitter, markers at
    15 Hz, six heartbeats at 20 Hz); returns the number of messages."""
    import numpy as np

    from shared.bus import messages as M
    from shared.bus.keys import Keys
    from shared.bus.mcap_io import RecordingWriter

    rng = np.random.default_rng(seed)
    k = Keys("walker1")
    t0 = time.time() - 3600
    events: list[tuple[float, str, bytes]] = []
    for i in range(int(seconds * 100)):
        t = t0 + i * 0.01 + float(rng.normal(0, 0.0002))
        events.append((t, k.odometry, M.encode(M.Odometry(seq=i, dt_s=0.01, d_left_m=0.006, d_right_m=0.006, stamp_s=t))))
        events.append((t + 0.00005, k.wheels, M.encode(M.WheelState(seq=i, alpha_left_rad=0.0, alpha_right_rad=0.0, stamp_s=t))))
    for i in range(int(seconds * 15)):
        t = t0 + i / 15 + 0.003
        events.append((t, k.markers, M.encode(M.MarkerObservation(marker_id=1, dx_m=0.5, dy_m=0.0, dtheta_rad=0.0, stamp_s=t))))
    for j, svc in enumerate(("motor-bridge", "localiser", "reconstructor", "classifier", "controller", "api")):
        for i in range(int(seconds * 20)):
            t = t0 + i * 0.05 + j * 0.0071
            events.append((t, k.heartbeat(svc), M.encode(M.Heartbeat(service=svc, pid=1, seq=i, stamp_s=t))))
    events.sort()
    w = RecordingWriter(path)
    for i, (t, key, data) in enumerate(events):
        w.write(key, data, int(t * 1e9), int(t * 1e9), i + 1)
    w.close()
    return len(events)


def _spacing_samples(log: dict[tuple[str, int], int], rx: list[tuple[int, str]]) -> dict[str, Any]:
    """Received vs recorded spacing (|Δrx − Δlog|, ms) of ``rx`` ((receive ns, key) in arrival order) against the
    recording's log times: over all keys interleaved (``all``), per key (``own``), and the drift from the schedule."""
    import numpy as np

    by_key: dict[str, list[int]] = {}  # recorded order = the order sent; match each received sample by (key, position)
    for (key, _seq), t in sorted(log.items(), key=lambda kv: kv[1]):
        by_key.setdefault(key, []).append(t)
    per_key: dict[str, list[tuple[int, int]]] = {}  # key → (log time, receive time) of its messages, in order
    for t_rx, key in rx:
        mine = per_key.setdefault(key, [])
        if len(mine) < len(by_key.get(key, [])):
            mine.append((by_key[key][len(mine)], t_rx))
    # each key's own stream: the spacing of its consecutive messages (a topic's rhythm, as a subscriber of it sees it)
    own = np.concatenate([np.abs(np.diff([q[1] for q in v]) - np.diff([q[0] for q in v])) / 1e6
                          for v in per_key.values() if len(v) > 1] or [np.zeros(1)])
    pairs = sorted(q for v in per_key.values() for q in v)
    lg = np.array([p[0] for p in pairs], dtype=np.int64)
    r = np.array([p[1] for p in pairs], dtype=np.int64)
    drift = ((r - r[0]) - (lg - lg[0])) / 1e6
    return {"received": len(rx), "all": np.abs(np.diff(r) - np.diff(lg)) / 1e6, "own": own,
            "drift": np.abs(drift - np.median(drift))}  # fmt: skip


def _spacing(samples: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The spacing figures (ms) of one or more runs' :func:`_spacing_samples`, pooled."""
    import numpy as np

    def cat(k: str) -> Any:
        return np.concatenate([s[k] for s in samples])

    sp, own, drift = cat("all"), cat("own"), cat("drift")
    return {"received": sum(s["received"] for s in samples),
            "spacing_error_p50_ms": round(float(np.percentile(sp, 50)), 4),
            "spacing_error_p99_ms": round(float(np.percentile(sp, 99)), 4),
            "spacing_error_max_ms": round(float(sp.max()), 4),
            "per_key_spacing_error_p50_ms": round(float(np.percentile(own, 50)), 4),
            "per_key_spacing_error_p99_ms": round(float(np.percentile(own, 99)), 4),
            "schedule_error_p99_ms": round(float(np.percentile(drift, 99)), 4)}  # fmt: skip


def replay_timing(*, seconds: float = 20.0, realtime: bool = False, floor: bool = True, rounds: int = 2,
                  say: Callable[[str], None] | None = None) -> dict[str, Any]:  # fmt: skip
    """``humanav replay --rate 1`` of :func:`synthetic_recording` (``seconds`` long) through a router to another
    process (``services.reliability.floor listen``, a plain zenoh subscriber), ``rounds`` times: the spacing of
    consecutive messages as received vs as recorded (|Δrx − Δlog|, ms) — over all keys interleaved, and per key
    (each key's consecutive messages) — and the drift from the schedule, pooled over the rounds. ``floor``: in every
    round, through the same router to a receiver of its own, a plain zenoh process (``services.reliability.floor
    pace``, no humanav code) publishes the same payloads at the same times, before the replay in odd rounds and
    after it in even ones (``floor`` in the result, ``p99_over_floor`` the ratios). ``realtime``: the whole chain
    on SCHED_FIFO — the router (``humanav router --realtime``), the receiver, and the replay (``--realtime``) or
    the floor's publisher; else all on the default scheduler."""
    import msgpack

    from services.launcher import Stack
    from shared.bus.mcap_io import load_recording

    say = _say(say)
    rt = ["--realtime"] if realtime else []
    with tempfile.TemporaryDirectory(prefix="humanav-bench-replay-") as d, \
            Stack(env={"HUMANAV_LOG_LEVEL": "WARNING"}) as st:  # fmt: skip
        st.start_router(args=rt)
        st.wait_alive(["router"], timeout=30)
        path = Path(d) / "synthetic.mcap"
        n = synthetic_recording(path, seconds)
        recorded = load_recording(path)[1]
        log = {(m.key, m.sequence): m.log_ns for m in recorded}
        sched = Path(d) / "schedule.msgpack"
        base = recorded[0].log_ns
        sched.write_bytes(msgpack.packb([[m.log_ns - base, m.key, m.data] for m in recorded]))
        env = st.env_for()
        cmds = {"replay": [sys.executable, "-m", "services.cli", "replay", str(path), "--rate", "1", "--keys",
                           "odometry,wheels,markers,heartbeat/*", "--json", "--no-restamp", *rt],
                "floor": [sys.executable, "-m", "services.reliability.floor", "pace", "--schedule", str(sched),
                          "--connect", st.endpoint, *rt]}  # fmt: skip
        listen = [sys.executable, "-m", "services.reliability.floor", "listen", "--in", f"humanav/{st.robot_id}/**",
                  "--count", str(n), "--connect", st.endpoint, *rt]  # fmt: skip
        got: dict[str, list[dict[str, Any]]] = {"replay": [], "floor": []}
        late: dict[str, list[float]] = {"replay": [], "floor": []}
        stderr = receiver = ""
        for i in range(max(1, rounds)):
            order = ["replay"] if not floor else (["floor", "replay"] if i % 2 == 0 else ["replay", "floor"])
            for what in order:
                say(f"bench replay: round {i + 1}, {what}: {n} messages over {seconds:g} s at rate 1")
                rx = subprocess.Popen(listen, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                      text=True, env=env)  # fmt: skip
                try:
                    assert rx.stdout is not None
                    receiver = rx.stdout.readline().strip()
                    if not receiver.startswith("ready"):
                        raise ReliabilityError(f"the receiver did not start: {rx.stderr.read() if rx.stderr else ''}")
                    time.sleep(0.3)  # its subscription reaches the router
                    out = subprocess.run(cmds[what], capture_output=True, text=True, timeout=seconds * 3 + 60, env=env)
                    if out.returncode != 0:
                        raise ReliabilityError(f"{what} failed: {out.stderr[-2000:]}")
                    try:
                        arrivals, _ = rx.communicate(timeout=15)  # it stops at n, or when stdin closes
                    except subprocess.TimeoutExpired as exc:
                        raise ReliabilityError(f"the receiver did not finish after the {what}") from exc
                finally:
                    if rx.poll() is None:
                        rx.kill()
                        rx.wait(5)
                got[what].append(_spacing_samples(log, [(int(t), str(k)) for t, k in json.loads(arrivals.strip())]))
                late[what].append(json.loads(out.stdout.strip().splitlines()[-1]).get("late_p99_ms") or 0.0)
                if what == "replay":
                    stderr = out.stderr.strip()[-300:]
    res: dict[str, Any] = {"messages": n, "rounds": max(1, rounds), **_spacing(got["replay"]),
                           "replayer_late_p99_ms": max(late["replay"]), "seconds": seconds, "realtime": realtime,
                           "receiver_realtime": receiver == "ready realtime", "replayer_stderr": stderr}  # fmt: skip
    if floor:
        fl = _spacing(got["floor"])
        res["floor"] = {**fl, "publisher_late_p99_ms": max(late["floor"])}
        res["p99_over_floor"] = {k: round(res[k] / fl[k], 3) if fl[k] > 0 else None
                                 for k in ("spacing_error_p99_ms", "per_key_spacing_error_p99_ms")}  # fmt: skip
    return res
