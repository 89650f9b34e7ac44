"""Control-loop latency through the online services (``humanav bench loop``): the simulated walker's
odometry published by the motor bridge → the torque command it receives, as the bridge measures it
(``MotorState.cmd_latency_ms``), during a mission on the cross map. ``crossing=True``: people cross the
walker's way (:data:`CROSSERS`) all along, so perception tracks them and the controller keeps, predicts
and plans around them on the same loop (compare the p99 with a run without)."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from typing import Any

from services.reliability.common import ONLINE, ReliabilityError, with_load
from services.reliability.faults import DEFAULT_GOAL, DEFAULT_START

#: ``bench loop --scenario crossing``: people crossing the walker's way through the junction, one every 4 s
CROSSERS = [{"id": f"x{k}", "route_s_m": 8.0 + 0.5 * (k % 3), "side": "right" if k % 2 else "left", "t_s": 4.0 + 4.0 * k,
             "length_m": 12.0, "speed_mps": 1.1} for k in range(8)]  # fmt: skip


def _stats(lat: Any) -> dict[str, float | None]:
    import numpy as np

    lat = np.asarray(lat, dtype=float)
    if not len(lat):
        return {"p50_ms": None, "p99_ms": None, "max_ms": None}
    return {"p50_ms": round(float(np.percentile(lat, 50)), 3), "p99_ms": round(float(np.percentile(lat, 99)), 3),
            "max_ms": round(float(lat.max()), 3)}  # fmt: skip


def raw_floor(*, topology: str, seconds: float, rate_hz: float, realtime: bool = False) -> dict[str, Any]:
    """The raw-zenoh chain (services/reliability/floor.py) through its own router, in ``topology`` (router and
    chain on SCHED_FIFO with ``realtime``)."""
    from services.launcher import Stack, free_port
    from services.reliability.floor import raw_chain

    with Stack(topology=topology) as st:
        st.start_router(args=["--realtime"] if realtime else [])
        st.wait_alive(["router"], timeout=30)
        return raw_chain(st.endpoint, topology=topology, seconds=seconds, rate_hz=rate_hz, free_port=free_port,
                         realtime=realtime)  # fmt: skip


def loop_latency(*, seconds: float = 10.0, rate_hz: float = 100.0, warmup_s: float = 2.0, crossing: bool = False,
                 say: Callable[[str], None] | None = None, topology: str | None = None,
                 floor: bool = True, realtime: bool | None = None) -> dict[str, Any]:  # fmt: skip
    """p50 / p99 / max command latency (ms), dropped and matched commands and the odometry rate over
    ``seconds`` after ``warmup_s``, the bridge publishing odometry at ``rate_hz``, the services in ``topology``
    (default ``bus.topology``). ``floor``: the raw-zenoh chain of the same topology runs in the same run, half its
    ``seconds`` before the stack and half after (``floor`` in the result, ``p99_over_floor`` their ratio).
    ``realtime`` (default ``bus.realtime``): the router, the control chain (``bus.realtime_services``) and the floor's
    processes on SCHED_FIFO."""
    from shared.settings import get_settings

    topology = topology or get_settings().bus.topology
    realtime = get_settings().bus.realtime if realtime is None else realtime
    say = say or (lambda m: None)
    floors: list[dict[str, Any]] = []

    def run_floor() -> None:
        say(f"bench: raw zenoh chain ({topology}), {seconds / 2:g} s")
        floors.append(raw_floor(topology=topology, seconds=seconds / 2, rate_hz=rate_hz, realtime=realtime))

    if floor:
        run_floor()
    res = _loop(seconds=seconds, rate_hz=rate_hz, warmup_s=warmup_s, crossing=crossing, say=say, topology=topology,
                realtime=realtime)  # fmt: skip
    res["topology"], res["realtime"] = topology, realtime
    if floor:
        run_floor()
        lat = [x for f in floors for x in f["latencies_ms"]]
        fl = {**_stats(lat), "dropped": sum(f["dropped"] for f in floors), "sent": sum(f["sent"] for f in floors),
              "topology": topology, "processes": 3}  # fmt: skip
        res["floor"] = fl
        res["p99_over_floor"] = round(res["p99_ms"] / fl["p99_ms"], 3) if res["p99_ms"] and fl["p99_ms"] else None
    return with_load(res)


def _loop(*, seconds: float, rate_hz: float, warmup_s: float, crossing: bool, say: Callable[[str], None] | None,
          topology: str, realtime: bool = False) -> dict[str, Any]:  # fmt: skip
    import numpy as np

    from services.harness import Harness
    from shared.bus.messages import MotorState
    from shared.guidance.missions import bench_mission
    from shared.maps.loading import load_map

    say = say or (lambda m: None)
    start, goal = DEFAULT_START, DEFAULT_GOAL  # cross map, west arm heading east → east arm
    env = {
        "HUMANAV_MOTOR__DRIVER": "sim",
        "HUMANAV_MOTOR__RATE_HZ": str(rate_hz),
        "HUMANAV_CONTROLLER__TRIGGER": "pose",
        "HUMANAV_MAPS__ACTIVE": "cross",
        "HUMANAV_LOCALISER__INITIAL_POSE": json.dumps(list(start)),
        "HUMANAV_SIM__SCENARIO": json.dumps({"map": "cross", "start": list(start), "goal": list(goal), "profile": "diligent",
                                             **({"pedestrians": CROSSERS} if crossing else {})}),
        "HUMANAV_LOG_LEVEL": "WARNING",
        "HUMANAV_BUS__REALTIME": "true" if realtime else "false",
    }
    from shared.bus.messages import ControllerDiagnostics

    with Harness(env=env, topology=topology) as h:
        h.start(*ONLINE, timeout=120)
        states = h.collect(h.keys.motor_state, MotorState)
        diags = h.collect(h.keys.controller_diag, ControllerDiagnostics)
        mission, fallback = bench_mission(load_map("cross"), start[:2], goal, mission_id="bench", robot_id=h.keys.robot_id,
                                          theta0=start[2])  # fmt: skip
        if fallback:
            say(f"bench: no behavioural-map route ({fallback}); using a route-only mission")
        h.publish(h.keys.mission, mission)
        time.sleep(warmup_s)
        n0 = len(states.messages)
        t0 = time.monotonic()
        time.sleep(seconds)
        t1 = time.monotonic()
        window = states.messages[n0:]
        links = {n: h.status(n).info.get("bus.peers") for n in h.stack.peer_services} if topology == "peer" else {}
        dwin = [d for d in diags.messages if d.stamp_s >= time.time() - (t1 - t0) - 0.5]
    if len(window) < 2:
        raise ReliabilityError("no motor state received: is the motor bridge running?")
    lat = np.array([m.cmd_latency_ms for m in window if m.cmd_latency_ms >= 0])
    return {
        **_stats(lat),
        "dropped": int(window[-1].dropped_total - window[0].dropped_total),
        "matched": int(window[-1].matched_total - window[0].matched_total),
        "samples": len(window),
        "rate_hz": round(len(window) / (t1 - t0), 2),
        "target_rate_hz": rate_hz,
        "seconds": seconds,
        "crossing": crossing,
        "steps_with_obstacles": sum(1 for d in dwin if d.obstacles > 0),
        "steps_on_detour": sum(1 for d in dwin if d.detour_id is not None),
        "steps_blocked": sum(1 for d in dwin if d.mode == "blocked"),
        "steps": len(dwin),
        **({"peer_links": links} if links else {}),
    }
