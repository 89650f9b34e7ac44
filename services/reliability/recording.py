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
import math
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
    from services.harness import Harness
    from shared.bus.messages import InitialPose, PersonState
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
        from services.harness import wait_until

        # the pose, then the mission, as a user would send them; the recorder sees both
        poses = h.collect(h.keys.pose, _pose_model())
        h.publish(h.keys.initial_pose, InitialPose(x_m=START[0], y_m=START[1], theta_rad=START[2], source="test"))
        poses.wait_for(lambda p: p.epoch == 1, timeout=20)
        mission, fallback = bench_mission(load_map("cross"), START[:2], GOAL, mission_id="replay-test",
                                          robot_id=h.keys.robot_id, theta0=START[2])  # fmt: skip
        if fallback:
            raise ReliabilityError(f"no behavioural-map route for the replay run: {fallback}")
        diags = h.collect(h.keys.controller_diag, _diag_model())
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


def _pose_model() -> Any:
    from shared.bus.messages import Pose

    return Pose


def _diag_model() -> Any:
    from shared.bus.messages import ControllerDiagnostics

    return ControllerDiagnostics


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
