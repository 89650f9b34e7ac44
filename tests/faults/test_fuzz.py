"""Malformed input: ≥ 10,000 malformed payloads on every key a service subscribes to, during a simulated
mission: no process dies, every payload is counted as rejected by every subscriber (exactly), the
mission still reaches its goal and no bad command is applied."""

from __future__ import annotations

from typing import Any

import pytest

from services import registry
from services.reliability.common import ONLINE
from services.reliability.fuzz import (
    FAMILY_WEIGHTS,
    fuzz_targets,
    make_plan,
    rejected_counter,
    resolve_key,
    weighted_payloads,
)
from shared.bus.fuzzing import example, is_rejected
from shared.bus.keys import Keys
from shared.bus.messages import Mission, Pose

KEYS = Keys("walker1")


def test_every_registry_subscription_resolves_to_a_key_and_a_model() -> None:
    from shared.bus import messages

    for spec in registry.SERVICES:
        for attr, model in spec.subscribes:
            assert resolve_key(KEYS, attr).startswith("humanav/walker1/")
            assert issubclass(getattr(messages, model), messages.Message)


class _RecordingBus:
    """Records what a service's setup() subscribes to."""

    def __init__(self) -> None:
        from shared.bus.session import Counters

        self.keys = KEYS
        self.counters = Counters()
        self.subs: set[tuple[str, str]] = set()
        self._decls: list[Any] = []
        outer = self

        class Session:
            def declare_queryable(self, key: str, cb: Any) -> Any:
                # only ``classify`` reads a request payload; ``pose/history`` takes none
                if key == KEYS.classify:
                    outer.subs.add((key, "ClassifyRequest"))
                return self

            def get(self, key: str, **kw: Any) -> list[Any]:  # the reconstructor's pose-history refill
                return []

            def declare_subscriber(self, key: str, cb: Any) -> Any:
                return self

            def undeclare(self) -> None:
                pass

        self.session = Session()

    def publisher(self, key: str, model: Any, **kw: Any) -> Any:
        class P:
            def put(self, m: Any) -> None:
                pass

        return P()

    def subscribe(self, key: str, model: Any, cb: Any, **kw: Any) -> Any:
        self.subs.add((key, model.__name__))

    def queryable(self, key: str, cb: Any) -> Any:
        return self.session.declare_queryable(key, cb)

    def watch_liveliness(self, key: str, cb: Any) -> Any:
        return None


@pytest.mark.parametrize("name", ONLINE)
def test_registry_subscribes_matches_what_the_service_subscribes_to(name: str) -> None:
    import logging
    import threading

    from services.base import ServiceContext, load_service_class
    from shared.settings import get_settings

    spec = registry.get(name)
    bus = _RecordingBus()
    ctx = ServiceContext(settings=get_settings(), bus=bus, keys=KEYS, counters=bus.counters,  # type: ignore[arg-type]
                         stop=threading.Event(), log=logging.getLogger("test"))  # fmt: skip
    svc = load_service_class(spec.target)(ctx)
    svc.setup()
    try:
        assert bus.subs == {(resolve_key(KEYS, a), m) for a, m in spec.subscribes}
    finally:
        svc.teardown()


def test_every_process_counts_rejections_by_the_whole_topic() -> None:
    assert rejected_counter("api", KEYS.motor_state) == "rejected.motor/state"
    assert rejected_counter("api", KEYS.status("controller")) == "rejected.status"
    assert rejected_counter("localiser", KEYS.status("controller")) == "rejected.status/controller"
    assert rejected_counter("controller", KEYS.mission_cancel) == "rejected.mission/cancel"


def test_fuzz_targets_merge_subscribers_of_a_key() -> None:
    t = {x.key: x for x in fuzz_targets(KEYS, ["reconstructor", "controller", "api"])}
    assert [s for s, _ in t[KEYS.pose].subscribers] == ["reconstructor", "controller", "api"]
    assert t[KEYS.pose].model is Pose


def test_weighted_payloads_are_all_rejected_and_huge_is_rare() -> None:
    got = list(weighted_payloads(Mission, example(Mission), 400, seed=3))
    assert len(got) == 400
    assert all(is_rejected(b, Mission) for _, b in got)
    fams = [f for f, _ in got]
    assert fams.count("huge") < 0.05 * len(fams) and FAMILY_WEIGHTS["huge"] < 0.05
    assert {"bytes", "shape", "value", "robot"} <= set(fams)


def test_plan_expects_payloads_times_subscribers() -> None:
    plan = make_plan(KEYS, ["reconstructor", "controller"], 90, seed=1, weights={"bytes": 1, "shape": 1})
    exp = plan.expected()
    n = len(plan.payloads[KEYS.pose])
    assert exp[("reconstructor", "rejected.pose")] == n and exp[("controller", "rejected.pose")] == n
    assert plan.total >= 90


@pytest.mark.integration
@pytest.mark.slow
def test_ten_thousand_malformed_payloads_during_a_mission(tmp_path) -> None:
    from services.reliability.fuzz import run_fuzz

    res = run_fuzz(payloads=10_000, rate=700.0, seed=1, log_dir=tmp_path / "logs")
    assert res["payloads"] >= 10_000
    assert res["crashes"] == 0, (res["crashed"], res["not_alive"])
    assert res["exact"], res["mismatch"]
    assert res["counted"] == res["expected"]
    assert res["query_no_reply"] == 0
    assert res["goal_reached"]
    assert res["bad_commands_applied"] == 0
