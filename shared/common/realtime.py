"""Real-time scheduling for a process that must keep time (``humanav replay --realtime``, ``humanav router
--realtime``): SCHED_FIFO, set before the process opens its zenoh session so that the session's threads, created
afterwards, inherit it. Needs the privilege (root, or CAP_SYS_NICE / an rtprio limit); without it the caller says
so and runs on under the default scheduler."""

from __future__ import annotations

import os


def realtime(priority: int = 10) -> str | None:
    """Switch the calling thread (and the threads it starts from now on) to SCHED_FIFO at ``priority``; None on
    success, else why not (not permitted, not on this OS …)."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))  # type: ignore[attr-defined]
        return None
    except (AttributeError, OSError) as exc:
        return f"{type(exc).__name__}: {exc}"
