"""The control chain's own Python work per odometry sample, in one process (``humanav bench chain``).

The real localiser and controller objects, built on a :class:`shared.bus.local.LocalBus` (no zenoh, no other
process), on the cross map with the loop benchmark's mission: each sample is an encoded Odometry that is decoded and
handed to the localiser, its ``pose/control`` copy encoded, decoded and handed to the controller, whose steering
command is encoded and decoded as the motor bridge would. The wheel state and (every tenth sample) a confidence
reach the controller before each pose, as on the bus. Timed per sample: the localiser (decode + callback, up to
its put), the controller (decode + callback: step, steering and diagnostics) and the bridge's decode.

``gap_ms`` apart (default 10 ms, the 100 Hz chain's spacing, when a process wakes with cold caches — the cost
that the loop benchmark sees) and back to back (``gap_ms`` 0: warm). The floor, in the same run and at the same
spacing: what the raw-zenoh chain's processes do per sample (services/reliability/floor.py: msgpack unpack + pack
at each relay, an unpack at the end, on ~200 B maps).
"""

from __future__ import annotations

import time
from typing import Any

from services.reliability.faults import DEFAULT_GOAL, DEFAULT_START


def _percentiles(values: list[float]) -> dict[str, float]:
    import numpy as np

    a = np.asarray(values, dtype=float) * 1e6
    return {"p50_us": round(float(np.percentile(a, 50)), 1), "p99_us": round(float(np.percentile(a, 99)), 1)}


def _floor(samples: int, gap_s: float) -> list[float]:
    """The raw chain's per-sample work: two relays (unpack, pack) and the end's unpack of ~200 B msgpack maps."""
    import msgpack

    from services.reliability.floor import PAD

    payload = msgpack.packb({"seq": 0, "t": time.time(), "pad": b"x" * PAD})
    out = []
    for _ in range(samples):
        if gap_s:
            time.sleep(gap_s)
        t0 = time.perf_counter()
        p = msgpack.packb(msgpack.unpackb(payload))
        p = msgpack.packb(msgpack.unpackb(p))
        msgpack.unpackb(p)
        out.append(time.perf_counter() - t0)
    return out


def _chain(samples: int, gap_s: float) -> dict[str, list[float]]:
    from services.base import in_process
    from services.controller import Controller
    from services.localiser import Localiser
    from shared.bus.messages import Confidence, Odometry, Pose, SteeringCommand, WheelState, decode, encode
    from shared.guidance.missions import bench_mission
    from shared.maps.loading import load_map
    from shared.settings import Settings

    s = Settings(maps={"active": "cross"}, localiser={"initial_pose": list(DEFAULT_START), "public_pose_delay_s": 0.0},
                 controller={"trigger": "pose"})  # fmt: skip
    loc, lbus = in_process(Localiser, s)
    ctl, cbus = in_process(Controller, s)
    k = loc.keys
    mission, _fallback = bench_mission(load_map("cross"), DEFAULT_START[:2], DEFAULT_GOAL, mission_id="bench",
                                       robot_id=k.robot_id, theta0=DEFAULT_START[2])  # fmt: skip
    ctl.on_mission(mission)
    rows: dict[str, list[float]] = {"localiser": [], "controller": [], "bridge_decode": [], "total": []}
    ticks = 0
    try:
        for i in range(samples):
            if gap_s:
                time.sleep(gap_s)
            ticks += 21
            odom = encode(Odometry(seq=i, dt_s=0.01, d_left_m=0.005, d_right_m=0.00505, ticks_left=ticks,
                                   ticks_right=ticks + i // 20))  # fmt: skip
            wheels = encode(WheelState(seq=i, alpha_left_rad=0.01, alpha_right_rad=0.01, effort_left_nm=0.0,
                                       effort_right_nm=0.0))  # fmt: skip
            if i % 10 == 0:
                x, y, _th = loc.ekf.pose
                ctl.on_confidence(Confidence(seq=i, p_left=0.1, p_right=0.1, p_straight=0.8, latent=[0.0] * 5, x_m=x,
                                             y_m=y, odom_stamp_s=time.time()))  # fmt: skip
            ctl.on_wheels(decode(wheels, WheelState))
            t0 = time.perf_counter()
            loc.on_odometry(decode(odom, Odometry))
            t1 = time.perf_counter()
            pose = encode(lbus.last(k.control_pose))
            t2 = time.perf_counter()
            ctl.on_pose(decode(pose, Pose))
            t3 = time.perf_counter()
            cmd = encode(cbus.last(k.steering))
            t4 = time.perf_counter()
            decode(cmd, SteeringCommand)
            t5 = time.perf_counter()
            lbus.clear()
            cbus.clear()
            for name, v in (("localiser", t1 - t0), ("controller", t3 - t2), ("bridge_decode", t5 - t4),
                            ("total", (t1 - t0) + (t3 - t2) + (t5 - t4))):  # fmt: skip
                rows[name].append(v)
    finally:
        loc.teardown()
        ctl.teardown()
    if ctl.mode != "guiding":
        from services.reliability.common import ReliabilityError

        raise ReliabilityError(f"the controller ended in mode {ctl.mode!r}, not guiding: the run measured no law")
    return rows


def chain_work(*, samples: int = 500, gap_ms: float = 10.0, warmup: int = 50) -> dict[str, Any]:
    """Per-sample work (µs, p50 / p99) of the chain's services in process, ``gap_ms`` apart and back to back, with
    the raw chain's per-sample work at the same spacing (``floor``) and the ratio of the p50s."""
    if samples < 10 or warmup < 0:
        raise ValueError("samples must be ≥ 10 and warmup ≥ 0")
    out: dict[str, Any] = {"samples": samples, "gap_ms": gap_ms}
    for label, gap in (("spaced", gap_ms / 1000.0), ("back_to_back", 0.0)):
        rows = _chain(samples + warmup, gap)
        floor = _floor(samples + warmup, gap)[warmup:]
        res = {name: _percentiles(v[warmup:]) for name, v in rows.items()}
        res["floor"] = _percentiles(floor)
        res["total_over_floor_p50"] = round(res["total"]["p50_us"] / res["floor"]["p50_us"], 2)
        out[label] = res
    return out
