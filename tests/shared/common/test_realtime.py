"""shared.common.realtime: SCHED_FIFO for a thread that keeps time, or why not (the whole process: in
tests/services/test_base.py, on a service process of its own)."""

from __future__ import annotations

import os
import threading

from shared.common.realtime import realtime


def test_realtime_switches_the_calling_thread_only_or_says_why_not():
    seen: dict[str, object] = {}

    def worker() -> None:  # a thread of its own: the test process keeps its scheduler
        seen["why"] = realtime(5, whole_process=False)
        seen["policy"] = os.sched_getscheduler(0)
        seen["priority"] = os.sched_getparam(0).sched_priority

    t = threading.Thread(target=worker)
    t.start()
    t.join(10)
    if seen["why"] is None:  # permitted (root in CI)
        assert seen["policy"] == os.SCHED_FIFO and seen["priority"] == 5
    else:  # not permitted: a reason a user can read, and nothing changed
        assert "Error" in str(seen["why"]) and seen["policy"] == os.SCHED_OTHER
    assert os.sched_getscheduler(0) == os.SCHED_OTHER  # this thread untouched
