"""Malformed input on every subscribed key (``humanav bench fuzz``, tests/faults/test_fuzz.py).

:func:`fuzz_targets` / :func:`make_plan`: malformed payloads (shared.bus.fuzzing) on every key a running
service subscribes to (``services.registry.ServiceSpec.subscribes``), plus the expected rejection count per
(service, counter) = payloads on the key × its subscribers. :class:`Fuzzer` publishes a plan reliably with
BLOCK congestion control and paced; :class:`StatusBoard` and :func:`count_rejections` read the services'
rejection counters back. :func:`run_fuzz` is the whole bench during a simulated mission.
"""

from __future__ import annotations

import contextlib
import tempfile
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from services.reliability.common import ONLINE, ReliabilityError, api_env
from shared.bus.keys import Keys

FAMILY_WEIGHTS: dict[str, float] = {"bytes": 0.25, "shape": 0.25, "value": 0.25, "robot": 0.24, "huge": 0.01}


@dataclass(frozen=True)
class FuzzTarget:
    """One key to fuzz, its model and who must reject what arrives on it."""

    attr: str
    key: str
    model_name: str
    subscribers: tuple[tuple[str, str], ...]  # (service, counter in its status, e.g. "rejected.pose")
    query: bool = False

    @property
    def model(self) -> Any:
        from shared.bus import messages

        return getattr(messages, self.model_name)


def resolve_key(keys: Keys, attr: str) -> str:
    """``"pose"`` → keys.pose; ``"heartbeat:controller"`` → keys.heartbeat("controller"); ``"status:*"`` → keys.status("fuzz")."""
    name, _, arg = attr.partition(":")
    if arg:
        return getattr(keys, name)("fuzz" if arg == "*" else arg)  # type: ignore[no-any-return]
    return getattr(keys, name)  # type: ignore[no-any-return]


def rejected_counter(service: str, key: str) -> str:
    """The status counter a service increments for a bad payload on ``key``.

    Every process counts ``rejected.<topic>`` (shared.bus.session: ``motor/state`` →
    ``rejected.motor/state``); the API watches every service's status on one wildcard
    subscriber and counts those as ``rejected.status``."""
    from shared.bus.session import topic_of

    topic = topic_of(key)
    if service == "api" and topic.startswith("status/"):
        topic = "status"
    return f"rejected.{topic}"


def fuzz_targets(keys: Keys, services: Iterable[str]) -> list[FuzzTarget]:
    from services import registry

    by_key: dict[tuple[str, str, str], list[tuple[str, str]]] = {}
    for name in services:
        for attr, model_name in registry.get(name).subscribes:
            key = resolve_key(keys, attr)
            by_key.setdefault((attr, key, model_name), []).append((name, rejected_counter(name, key)))
    return [FuzzTarget(a, k, m, tuple(subs), query=(a == "classify")) for (a, k, m), subs in by_key.items()]


def weighted_payloads(model: Any, valid: Any, count: int, seed: int = 0,
                      weights: Mapping[str, float] = FAMILY_WEIGHTS) -> Iterator[tuple[str, bytes]]:  # fmt: skip
    """``count`` payloads of ``shared.bus.fuzzing``'s families drawn with ``weights``, each one rejected."""
    import numpy as np

    from shared.bus.fuzzing import FAMILIES, is_rejected, malformed

    fams = [f for f in FAMILIES if weights.get(f, 0) > 0]
    p = np.array([weights[f] for f in fams], float)
    p /= p.sum()
    rng = np.random.default_rng(seed)
    produced = 0
    while produced < count:
        fam = fams[int(rng.choice(len(fams), p=p))]
        b = malformed(model, valid, rng, fam)
        if is_rejected(b, model, valid.robot_id):
            produced += 1
            yield fam, b


@dataclass
class FuzzPlan:
    targets: list[FuzzTarget]
    payloads: dict[str, list[tuple[str, bytes]]]  # key → [(family, bytes)]

    @property
    def total(self) -> int:
        return sum(len(v) for v in self.payloads.values())

    def expected(self) -> dict[tuple[str, str], int]:
        """(service, counter) → rejections expected."""
        out: dict[tuple[str, str], int] = {}
        for t in self.targets:
            n = len(self.payloads[t.key])
            for svc, counter in t.subscribers:
                out[(svc, counter)] = out.get((svc, counter), 0) + n
        return out

    def families(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for v in self.payloads.values():
            for fam, _ in v:
                out[fam] = out.get(fam, 0) + 1
        return out

    def bytes_total(self) -> int:
        return sum(len(b) for v in self.payloads.values() for _, b in v)


def make_plan(keys: Keys, services: Iterable[str], total: int, seed: int = 0,
              weights: Mapping[str, float] = FAMILY_WEIGHTS) -> FuzzPlan:  # fmt: skip
    """Split ``total`` payloads evenly over every subscribed key of ``services``."""
    from shared.bus.fuzzing import example

    targets = fuzz_targets(keys, services)
    if not targets:
        raise ReliabilityError("no subscribed keys to fuzz (services.registry subscribes is empty)")
    per = -(-total // len(targets))
    payloads: dict[str, list[tuple[str, bytes]]] = {}
    for i, t in enumerate(targets):
        valid = example(t.model, keys.robot_id)
        payloads[t.key] = list(weighted_payloads(t.model, valid, per, seed=seed * 1000 + i, weights=weights))
    return FuzzPlan(targets, payloads)


class Fuzzer:
    """Publishes a :class:`FuzzPlan` on an open session: reliable, BLOCK congestion control, paced.

    Publications interleave the keys; ``rate_hz`` bounds payloads per second and
    ``bytes_per_s`` the volume (the few multi-MB payloads wait their turn). Queryable keys
    (``classify``) are fuzzed with ``get`` from a second thread; each bad query must be
    answered with an error reply.
    """

    def __init__(self, session: Any, plan: FuzzPlan, *, rate_hz: float = 700.0, bytes_per_s: float = 30e6,
                 stop: threading.Event | None = None) -> None:  # fmt: skip
        self.session = session
        self.stop = stop or threading.Event()
        self.plan = plan
        self.rate_hz = rate_hz
        self.bytes_per_s = bytes_per_s
        self.sent: dict[str, int] = {k: 0 for k in plan.payloads}
        self.query_errors = 0
        self.query_no_reply = 0
        self.t_start = self.t_end = 0.0

    def run(self) -> None:
        import zenoh

        pubs = {}
        pub_keys = [t.key for t in self.plan.targets if not t.query]
        q_keys = [t.key for t in self.plan.targets if t.query]
        for k in pub_keys:
            pubs[k] = self.session.declare_publisher(
                k, congestion_control=zenoh.CongestionControl.BLOCK, reliability=zenoh.Reliability.RELIABLE, express=False
            )
        time.sleep(0.5)  # let the router propagate the publishers' routes
        share = len(q_keys) / max(1, len(q_keys) + len(pub_keys))
        self.t_start = time.time()
        qt = threading.Thread(target=self._queries, args=(q_keys, self.rate_hz * share), daemon=True)
        qt.start()
        order = [(k, i) for i in range(max((len(self.plan.payloads[k]) for k in pub_keys), default=0)) for k in pub_keys
                 if i < len(self.plan.payloads[k])]  # fmt: skip
        rate = self.rate_hz * (1 - share) if q_keys else self.rate_hz
        t0 = time.monotonic()
        volume = 0.0
        for n, (k, i) in enumerate(order):
            if self.stop.is_set():
                break
            b = self.plan.payloads[k][i][1]
            pubs[k].put(b)
            self.sent[k] += 1
            volume += len(b)
            due = max(n / rate, volume / self.bytes_per_s)
            wait = t0 + due - time.monotonic()
            if wait > 0:
                time.sleep(wait)
        qt.join()
        self.t_end = time.time()
        for p in pubs.values():
            with contextlib.suppress(Exception):
                p.undeclare()

    def _queries(self, keys: list[str], rate: float) -> None:
        from shared.bus.messages import ClassifyReply, DecodeError, decode

        t0 = time.monotonic()
        n = 0
        for k in keys:
            for _fam, b in self.plan.payloads[k]:
                if self.stop.is_set():
                    return
                got = False
                for reply in self.session.get(k, payload=b, timeout=20.0):
                    if reply.ok is None:
                        continue
                    got = True
                    with contextlib.suppress(DecodeError):
                        if decode(reply.ok.payload.to_bytes(), ClassifyReply).error:
                            self.query_errors += 1
                if not got:
                    self.query_no_reply += 1
                self.sent[k] += 1
                n += 1
                wait = t0 + n / max(rate, 1.0) - time.monotonic()
                if wait > 0:
                    time.sleep(wait)


class StatusBoard:
    """The latest ServiceStatus of every service (``status/*``)."""

    def __init__(self, bus: Any) -> None:
        from shared.bus.messages import ServiceStatus

        self.latest: dict[str, Any] = {}
        self._lock = threading.Lock()
        bus.subscribe(bus.keys.status_all, ServiceStatus, self._on)

    def _on(self, m: Any) -> None:
        with self._lock:
            self.latest[m.service] = m

    def counters(self, service: str) -> dict[str, int]:
        with self._lock:
            m = self.latest.get(service)
            return dict(m.counters) if m is not None else {}

    def wait_fresh(self, services: Iterable[str], after: float, timeout: float = 10.0) -> bool:
        deadline = time.monotonic() + timeout
        wanted = list(services)
        while time.monotonic() < deadline:
            with self._lock:
                if all(s in self.latest and self.latest[s].stamp_s >= after for s in wanted):
                    return True
            time.sleep(0.05)
        return False


def count_rejections(board: StatusBoard, baseline: Mapping[str, Mapping[str, int]],
                     expected: Mapping[tuple[str, str], int], timeout: float = 30.0) -> dict[tuple[str, str], int]:  # fmt: skip
    """Counter deltas since ``baseline``; waits until each reaches its expectation or stops moving."""
    deadline = time.monotonic() + timeout
    last: dict[tuple[str, str], int] = {}
    stable_since = time.monotonic()
    while True:
        now = {(s, c): board.counters(s).get(c, 0) - baseline.get(s, {}).get(c, 0) for (s, c) in expected}
        if all(now[k] >= expected[k] for k in expected):
            time.sleep(1.2)  # one more status period: nothing beyond the expectation
            return {(s, c): board.counters(s).get(c, 0) - baseline.get(s, {}).get(c, 0) for (s, c) in expected}
        if now != last:
            last, stable_since = now, time.monotonic()
        if time.monotonic() - stable_since > 5.0 or time.monotonic() > deadline:
            return now
        time.sleep(0.2)



def run_fuzz(*, payloads: int, rate: float, seed: int = 0, with_api: bool = True, timeout: float = 120.0,
             log_dir: Path | None = None, say: Callable[[str], None] | None = None) -> dict[str, Any]:  # fmt: skip
    """``payloads`` malformed payloads at ≤ ``rate``/s on every key the online services (and the API) subscribe
    to, during a simulated mission (:class:`services.reliability.faults.MissionRun`); then wait ≤ ``timeout`` s
    for the goal. Crashes, exact rejection counts, goal reached, bad commands applied."""
    from services.harness import Harness
    from services.reliability.faults import MissionRun

    say = say or (lambda m: None)
    services = list(ONLINE) + (["api"] if with_api else [])
    with tempfile.TemporaryDirectory(prefix="humanav-fuzz-") as tmp_s:
        tmp = Path(tmp_s)
        api_environ, _port, _token = api_env(tmp)
        with Harness(env={"HUMANAV_LOG_LEVEL": "WARNING"}, log_dir=log_dir or tmp / "logs") as h:
            t0 = time.monotonic()
            plan = make_plan(h.keys, services, payloads, seed=seed)
            say(f"{plan.total} payloads on {len(plan.targets)} keys ({plan.bytes_total() / 1e6:.0f} MB) generated in "
                f"{time.monotonic() - t0:.1f} s; families {plan.families()}")  # fmt: skip
            board = StatusBoard(h.bus)
            run = MissionRun(h, log=say, start_delay_s=1.0)
            if with_api:
                run.spawn("api", api_environ)
            run.open()
            if with_api:
                run.wait_alive(["api"], timeout=120)
            if run.wait_guiding(time.time(), timeout=30) is None:
                say("warning: not guiding before fuzzing")
            t_base = time.time()
            if not board.wait_fresh(services, after=t_base, timeout=10):
                raise ReliabilityError("no fresh status from every service")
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
