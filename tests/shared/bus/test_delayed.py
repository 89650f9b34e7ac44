"""The delayed publisher: each message its delay after it was handed over, in order, from its own thread."""

from __future__ import annotations

import threading
import time
from typing import Any

import pytest

from shared.bus.delayed import DelayedPublisher
from tests.factories import wait_until


class _Pub:
    def __init__(self) -> None:
        self.out: list[tuple[float, Any, str]] = []
        self.undeclared = False

    def put(self, m: Any) -> None:
        self.out.append((time.monotonic(), m, threading.current_thread().name))

    def undeclare(self) -> None:
        self.undeclared = True


def test_messages_go_out_their_delay_later_in_order_from_another_thread() -> None:
    pub = _Pub()
    d = DelayedPublisher(pub, 0.05, name="late")
    handed = []
    for k in range(5):
        handed.append(time.monotonic())
        d.put(k)
    assert pub.out == []  # put only enqueues
    wait_until(lambda: len(pub.out) == 5, timeout=5)
    assert [m for _t, m, _n in pub.out] == [0, 1, 2, 3, 4]
    assert all(t >= h + 0.05 for (t, _m, _n), h in zip(pub.out, handed, strict=True))
    assert {n for _t, _m, n in pub.out} == {"late"} and d.sent == 5
    d.undeclare()
    assert pub.undeclared


def test_no_delay_puts_at_once_on_the_callers_thread() -> None:
    pub = _Pub()
    d = DelayedPublisher(pub, 0.0)
    d.put("a")
    assert [(m, n) for _t, m, n in pub.out] == [("a", threading.current_thread().name)]
    d.undeclare()
    assert pub.undeclared


def test_undeclare_stops_the_thread_and_drops_what_is_queued() -> None:
    pub = _Pub()
    d = DelayedPublisher(pub, 0.5)
    thread = d._thread
    assert thread is not None and thread.is_alive()
    d.put("late")
    d.undeclare()
    assert not thread.is_alive()
    time.sleep(0.6)  # past the message's due time: it was dropped, not published
    assert pub.out == [] and pub.undeclared


@pytest.mark.parametrize("bad", [-0.001, float("nan")])
def test_a_negative_or_nan_delay_is_refused(bad: float) -> None:
    with pytest.raises(ValueError, match="delay_s"):
        DelayedPublisher(_Pub(), bad)


def test_a_put_that_raises_is_counted_and_the_next_message_still_goes_out() -> None:
    class Flaky(_Pub):
        def put(self, m: Any) -> None:
            if m == "bad":
                raise RuntimeError("session hiccup")
            super().put(m)

    pub = Flaky()
    d = DelayedPublisher(pub, 0.01)
    for m in ("a", "bad", "b"):
        d.put(m)
    wait_until(lambda: len(pub.out) == 2, timeout=5)
    assert [m for _t, m, _n in pub.out] == ["a", "b"] and d.errors == 1 and d.sent == 2
    d.undeclare()
