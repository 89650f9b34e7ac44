"""Memory over a soak (``humanav bench soak``, tests/faults/test_load.py): :class:`RssSampler` samples the
resident memory of every process, :func:`rss_growth` compares minute 2 with the last minute, :func:`run_soak`
is the whole stack under continuous load."""

from __future__ import annotations

import contextlib
import statistics
import tempfile
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from services.reliability.common import ONLINE, api_env


def pids_of(stack: Any) -> dict[str, int]:
    """name → pid of every live child of a :class:`services.launcher.Stack`."""
    return {n: c.pid for n, c in stack.children.items() if c.alive()}


class RssSampler:
    """Samples the resident set size of named processes every ``period_s`` (psutil), in a thread."""

    def __init__(self, pids: Mapping[str, int] | Callable[[], Mapping[str, int]], period_s: float = 1.0) -> None:
        self._pids = pids
        self.period_s = period_s
        self.samples: dict[str, list[tuple[float, int]]] = {}
        self.t0 = time.monotonic()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="rss", daemon=True)

    def start(self) -> RssSampler:
        self.t0 = time.monotonic()
        self._thread.start()
        return self

    def sample_once(self) -> None:
        import psutil

        pids = self._pids() if callable(self._pids) else self._pids
        t = time.monotonic() - self.t0
        for name, pid in pids.items():
            with contextlib.suppress(psutil.Error):
                self.samples.setdefault(name, []).append((t, int(psutil.Process(pid).memory_info().rss)))

    def _run(self) -> None:
        while not self._stop.is_set():
            self.sample_once()
            self._stop.wait(self.period_s)

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(5)


def rss_growth(samples: Sequence[tuple[float, int]], *, base: tuple[float, float] = (60.0, 120.0),
               last_s: float = 60.0) -> dict[str, float | None]:  # fmt: skip
    """Median RSS of the ``base`` window (minute 2, after warm-up) against the median of the last ``last_s``."""
    if not samples:
        return {"base_mb": None, "last_mb": None, "growth_pct": None}
    t_end = samples[-1][0]
    b = [r for t, r in samples if base[0] <= t < base[1]]
    last = [r for t, r in samples if t >= t_end - last_s]
    if not b or not last:
        return {"base_mb": None, "last_mb": None, "growth_pct": None}
    mb, ml = statistics.median(b), statistics.median(last)
    return {"base_mb": round(mb / 2**20, 2), "last_mb": round(ml / 2**20, 2), "growth_pct": round(100.0 * (ml - mb) / mb, 2)}


def run_soak(*, seconds: float, log_dir: Path | None = None, say: Callable[[str], None] | None = None, sample_s: float = 1.0,
             fuzz_hz: float = 20.0) -> dict[str, Any]:  # fmt: skip
    """Whole stack (router, the online services, api) under continuous load for ``seconds``; RSS sampled every ``sample_s``.

    Load: the straight-push simulated walker (no scenario: it never arrives) guided along a 500 m straight
    mission (odometry → pose → window → confidence → command at 100 Hz), the API's status polled at 10 Hz
    plus one live event stream, one classify query per second and a trickle of malformed payloads."""
    import httpx

    from services.harness import Harness
    from services.reliability.fuzz import Fuzzer, StatusBoard, make_plan
    from shared.bus.messages import ClassifyRequest, Mission, MotorState, encode
    from shared.guidance.missions import straight_mission

    say = say or (lambda m: None)
    with_api = True
    services = list(ONLINE) + (["api"] if with_api else [])
    env = {"HUMANAV_LOG_LEVEL": "WARNING", "HUMANAV_MOTOR__DRIVER": "sim", "HUMANAV_MAPS__ACTIVE": "cross",
           "HUMANAV_LOCALISER__INITIAL_POSE": "[0.0, 0.0, 0.0]", "HUMANAV_CONTROLLER__TRIGGER": "pose"}  # fmt: skip
    with tempfile.TemporaryDirectory(prefix="humanav-soak-") as tmp_s:
        tmp = Path(tmp_s)
        api_environ, port, _token = api_env(tmp)
        with Harness(env=env, log_dir=log_dir or tmp / "logs") as h:
            h.start(*ONLINE, timeout=180)
            if with_api:
                h.start("api", env=api_environ, timeout=180)
            states: list[tuple[int, int, int]] = []  # (seq, dropped_total, matched_total)
            h.bus.subscribe(h.keys.motor_state, MotorState, lambda m: states.append((m.seq, m.dropped_total, m.matched_total)))
            board = StatusBoard(h.bus)
            pub = h.bus.publisher(h.keys.mission, Mission, drop=False)
            time.sleep(0.3)
            pub.put(straight_mission(0.0, 0.0, 500.0, 0.0, mission_id="soak", robot_id=h.keys.robot_id))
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
            sampler = RssSampler(lambda: pids_of(h.stack), sample_s).start()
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
