"""``humanav bench harness``: what the test harness (and its pytest plugin's ``humanav_harness``) costs a test —
a fresh router, the given services started and alive, then everything stopped — over a few trials."""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any


def harness_startup(services: Sequence[str] = ("motor-bridge", "controller"), *, trials: int = 5,
                    env: dict[str, str] | None = None, say: Callable[[str], None] | None = None) -> dict[str, Any]:  # fmt: skip
    """Seconds per trial: ``open_s`` (router up, client session open), ``ready_s`` (+ every service alive:
    started together, as ``humanav_start(a, b)`` does), ``close_s`` (all stopped) and their sum ``test_s``."""
    from services.harness import Harness

    env = {"HUMANAV_LOG_LEVEL": "WARNING", "HUMANAV_MOTOR__DRIVER": "null", **(env or {})}
    runs = []
    with tempfile.TemporaryDirectory(prefix="humanav-bench-harness-") as tmp:
        for i in range(trials):
            t0 = time.perf_counter()
            h = Harness(env=env, log_dir=Path(tmp) / f"trial{i}")
            try:
                h.open()
                t1 = time.perf_counter()
                h.start(*services)
                t2 = time.perf_counter()
            finally:
                h.close()
            t3 = time.perf_counter()
            runs.append({"open_s": t1 - t0, "ready_s": t2 - t0, "close_s": t3 - t2, "test_s": t3 - t0})
            if say:
                say(f"trial {i + 1}/{trials}: ready {t2 - t0:.2f} s, closed {t3 - t2:.2f} s later")

    def stat(k: str) -> dict[str, float]:
        xs = sorted(r[k] for r in runs)
        return {"median": round(xs[len(xs) // 2], 3), "max": round(xs[-1], 3), "min": round(xs[0], 3)}

    return {"services": list(services), "trials": trials, **{k: stat(k) for k in ("open_s", "ready_s", "close_s", "test_s")}}
