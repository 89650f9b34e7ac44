"""The route planner warmed when the API starts, and the first plan on a map never built twice.

The first destination on a (map, behavioural map) pays for the classifier load (torch), the map's
roadmap (:func:`shared.planning.paths.get_prm`) and first-call costs: ≈ 1.5 s. :meth:`PlannerWarmup.start`
plans one route between two places of each configured robot's default map in a background thread
(start-up and ``/health`` do not wait). :meth:`PlannerWarmup.first_use` serialises the first plan on a
(map, behavioural map): a destination arriving while the warm-up (or another first destination) builds
waits for it instead of building the same roadmap again; later plans take no lock.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

log = logging.getLogger("humanav.api.warmup")


class PlannerWarmup:
    def __init__(self) -> None:
        self._ready: set[str] = set()
        self._locks: dict[str, threading.Lock] = {}
        self._guard = threading.Lock()
        self.thread: threading.Thread | None = None
        self.done = threading.Event()
        self.report: dict[str, Any] = {}

    @staticmethod
    def key(fmap: Any, artefact_id: str) -> str:
        return f"{fmap.content_hash()}:{artefact_id}"

    @contextlib.contextmanager
    def first_use(self, key: str) -> Iterator[bool]:
        """Around a plan on ``key``: the first ones run one at a time (a later one waits for the first);
        yields whether ``key`` was already planned on (once it is, nothing waits)."""
        if key in self._ready:
            yield True
            return
        with self._guard:
            lock = self._locks.setdefault(key, threading.Lock())
        with lock:
            ready = key in self._ready
            yield ready
            self._ready.add(key)

    def start(self, targets: Callable[[], list[tuple[str, Any, Any, Any]]],
              plan: Callable[[Any, Any, tuple[float, float], str], Any]) -> threading.Thread:  # fmt: skip
        """Warm in a daemon thread: ``targets()`` → [(key, fmap, bmap, label)], then ``plan(fmap, bmap, start, goal)``
        between the map's first two places (a map with fewer only gets its classifier and roadmap)."""

        def run() -> None:
            t0 = time.perf_counter()
            try:
                for key, fmap, bmap, label in targets():
                    t1 = time.perf_counter()
                    with self.first_use(key) as ready:
                        if not ready:
                            _warm_one(fmap, bmap, plan)
                    self.report[label] = round((time.perf_counter() - t1) * 1000.0, 1)
            except Exception as exc:  # noqa: BLE001 - a failed warm-up only makes the first destination slower
                log.warning("planner warm-up failed: %s: %s", type(exc).__name__, exc)
                self.report["error"] = f"{type(exc).__name__}: {exc}"[:300]
            finally:
                self.report["total_ms"] = round((time.perf_counter() - t0) * 1000.0, 1)
                log.info("planner warm-up: %s", self.report)
                self.done.set()

        self.thread = threading.Thread(target=run, name="planner-warmup", daemon=True)
        self.thread.start()
        return self.thread


def _warm_one(fmap: Any, bmap: Any, plan: Callable[[Any, Any, tuple[float, float], str], Any]) -> None:
    places = list(fmap.places)
    if len(places) >= 2:
        try:
            plan(fmap, bmap, (float(places[0].x), float(places[0].y)), places[1].name)
            return
        except Exception as exc:  # noqa: BLE001 - e.g. no route between those two: warm the parts instead
            log.info("warm-up route on %s failed (%s): warming the classifier and roadmap only", fmap.name, exc)
    from shared.bmap.route_reference import model_for
    from shared.planning.paths import get_prm

    model_for(bmap)
    get_prm(fmap)
