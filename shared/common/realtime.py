"""Real-time scheduling for a process that must keep time (``bus.realtime``, ``humanav router --realtime``,
``humanav replay --realtime``): SCHED_FIFO for every thread the process has (on Linux, from ``/proc/self/task``),
set before it opens its zenoh session so that the session's threads, created afterwards, inherit it. Needs the
privilege (root, or CAP_SYS_NICE / an rtprio limit); without it the caller says so and runs on under the default
scheduler."""

from __future__ import annotations

import os


def realtime(priority: int = 10, *, whole_process: bool = True) -> str | None:
    """Switch the calling thread — with ``whole_process`` every thread of the process — to SCHED_FIFO at
    ``priority`` (threads started afterwards inherit it); None on success, else why not (not permitted, not on this
    OS …)."""
    try:
        param = os.sched_param(priority)
        os.sched_setscheduler(0, os.SCHED_FIFO, param)  # type: ignore[attr-defined]
        if whole_process and os.path.isdir("/proc/self/task"):
            for tid in os.listdir("/proc/self/task"):
                try:
                    os.sched_setscheduler(int(tid), os.SCHED_FIFO, param)  # type: ignore[attr-defined]
                except ProcessLookupError:  # a thread that has just ended
                    pass
        return None
    except (AttributeError, OSError) as exc:
        return f"{type(exc).__name__}: {exc}"
