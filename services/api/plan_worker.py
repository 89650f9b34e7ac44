"""Route plans for destinations in a worker process (``api.plan_process``), off the API's interpreter lock.

A plan is a few milliseconds of pure-Python and numpy work (roadmap query, G2 fit, the route's windows through the
classifier, the cells' references). Run in the API process it holds the interpreter lock in turns with the event
loop that answers ``/status``: under load every status waits behind the plans and every plan takes several times
its own CPU time. :class:`PlanWorker` sends each plan to one process of its own (``spawn``: the API has a Zenoh
session open, and a forked child of it would share its sockets), which loads each map and behavioural map once
from the store's files — by path and content hash, so a replaced map is read again — and the classifier once, and
returns the Mission and the route's GeoJSON. The worker's planning code is the library's
(:func:`shared.guidance.missions.route_plan`), the same as in the API process. Its settings are the process
environment's, like the API's own planning code (``shared.settings.get_settings``) and the map builds'.

A worker that dies is replaced on the next plan and that plan is made in the API process (counted in
:attr:`PlanWorker.fallbacks`): a destination never fails because the worker did.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import gc
import logging
import multiprocessing
import os
import signal
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from services.api.bmap_access import BmapCache

log = logging.getLogger("humanav.api.plan")


@dataclass(frozen=True)
class PlanJob:
    """One destination's plan, everything by value or by file: what the worker needs to make it."""

    map_file: str
    map_hash: str
    bmap_file: str
    start: tuple[float, float]
    goal: Any  # (x, y) or a place name
    mission_id: str
    robot_id: str
    goal_tolerance_m: float | None


@dataclass(frozen=True)
class PlannedRoute:
    mission: Any  # shared.bus.messages.Mission
    route: dict[str, Any]  # GeoJSON Feature of the route (RouteReference.to_geojson)


class PlanFailed(Exception):
    """The worker's plan failed the way an in-process one does: ``kind`` "route" (a RouteError, with its
    ``route_kind``), "bmap" (a BehaviouralMapError) or "internal"."""

    def __init__(self, kind: str, message: str, route_kind: str | None = None) -> None:
        super().__init__(kind, message, route_kind)
        self.kind, self.message, self.route_kind = kind, message, route_kind

    def __str__(self) -> str:
        return self.message


# ---------------------------------------------------------------------- in the worker process
_MAPS: dict[tuple[str, str], Any] = {}  # (file, content hash) → map
_BMAPS = BmapCache()


def _load(job: PlanJob) -> tuple[Any, Any, bool]:
    """The job's map and behavioural map, each read once; and whether this call read one."""
    key = (job.map_file, job.map_hash)
    fmap = _MAPS.get(key)
    fresh = fmap is None or not _BMAPS.has(Path(job.bmap_file))
    if fmap is None:
        from shared import maps as map_io

        fmap = map_io.read_geojson(Path(job.map_file).read_bytes())
        if fmap.content_hash() != job.map_hash:
            raise PlanFailed("internal", f"{job.map_file} changed on disk: content {fmap.content_hash()[:12]}…, "
                                         f"the store's record {job.map_hash[:12]}…")  # fmt: skip
        if len(_MAPS) > 32:
            _MAPS.clear()
        _MAPS[key] = fmap
    return fmap, _BMAPS.load(Path(job.bmap_file)), fresh


def plan_in_this_process(job: PlanJob, fmap: Any, bmap: Any) -> PlannedRoute:
    """The plan (the library's :func:`route_plan`) on the job's map and behavioural map, loaded; raises
    :class:`PlanFailed`."""
    from shared.bmap.artefact import BehaviouralMapError
    from shared.bmap.route_reference import RouteError
    from shared.guidance.missions import route_plan

    try:
        plan = route_plan(fmap, bmap, job.start, job.goal, mission_id=job.mission_id, robot_id=job.robot_id,
                          goal_tolerance_m=job.goal_tolerance_m)  # fmt: skip
        return PlannedRoute(plan.mission, plan.reference.to_geojson())
    except RouteError as exc:
        raise PlanFailed("route", str(exc), getattr(exc, "kind", "route")) from None
    except BehaviouralMapError as exc:
        raise PlanFailed("bmap", str(exc)) from None


def _run(job: PlanJob) -> PlannedRoute:
    try:
        fmap, bmap, fresh = _load(job)
        out = plan_in_this_process(job, fmap, bmap)
    except PlanFailed:
        raise
    except Exception as exc:  # noqa: BLE001 - returned to the API as a 500 with the reason, the worker lives on
        raise PlanFailed("internal", f"route planning failed: {type(exc).__name__}: {exc}") from None
    if fresh:
        # what a first plan on a map loaded (torch, the classifier, the roadmap, the maps) out of the collector's way:
        # a full collection otherwise walks that whole heap in the middle of a later plan (as the API does when warm)
        gc.collect()
        gc.freeze()
    return out


# ---------------------------------------------------------------------- in the API process
class PlanWorker:
    """The worker process (started on first use), its restarts and the plans made in process instead."""

    def __init__(self, timeout_s: float = 60.0) -> None:
        self.timeout_s = timeout_s
        self._pool: concurrent.futures.ProcessPoolExecutor | None = None
        self._pid: int | None = None
        self._lock = threading.Lock()
        self.plans = 0
        self.restarts = 0
        self.fallbacks = 0
        self.closed = False

    def _get(self) -> concurrent.futures.ProcessPoolExecutor:
        with self._lock:
            if self.closed:
                raise RuntimeError("the route planner worker is shut down")
            if self._pool is None:
                pool = concurrent.futures.ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"))
                try:
                    self._pid = int(pool.submit(os.getpid).result(self.timeout_s))  # started; whom to stop if stuck
                except BaseException:
                    pool.shutdown(wait=False, cancel_futures=True)
                    raise
                self._pool = pool
            return self._pool

    def _broken(self, pool: concurrent.futures.ProcessPoolExecutor, why: str) -> None:
        with self._lock:
            if self._pool is pool:
                self._pool = None
                self.restarts += 1
                log.warning("route planner worker lost (%s): a new one starts with the next plan", why)
        pool.shutdown(wait=False, cancel_futures=True)

    def plan(self, job: PlanJob, fallback: Any) -> PlannedRoute:
        """The plan made by the worker; ``fallback()`` (the same plan in this process) if the worker is gone or
        does not answer within ``timeout_s``. Raises :class:`PlanFailed` as the plan does."""
        try:
            pool = self._get()
        except Exception as exc:  # noqa: BLE001 - no worker process: plan here
            log.warning("route planner worker cannot start (%s: %s): planning in the API process", type(exc).__name__, exc)
            self.fallbacks += 1
            return fallback()
        try:
            fut = pool.submit(_run, job)
            out = fut.result(self.timeout_s)
            self.plans += 1
            return out
        except PlanFailed:
            self.plans += 1
            raise
        except concurrent.futures.TimeoutError:
            self._terminate()
            self._broken(pool, f"no answer in {self.timeout_s:g} s")
        except (concurrent.futures.process.BrokenProcessPool, RuntimeError, OSError) as exc:
            self._broken(pool, f"{type(exc).__name__}: {exc}")
        self.fallbacks += 1
        return fallback()

    def _terminate(self) -> None:
        pid, self._pid = self._pid, None
        if pid is not None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGTERM)

    @property
    def pid(self) -> int | None:
        """The worker's process id, once it runs."""
        return self._pid if self._pool is not None else None

    def close(self) -> None:
        with self._lock:
            self.closed = True
            pool, self._pool = self._pool, None
        if pool is not None:  # the running plan finishes (milliseconds), then the worker exits; a stuck one is stopped
            t = threading.Thread(target=pool.shutdown, kwargs={"wait": True, "cancel_futures": True}, daemon=True)
            t.start()
            t.join(3.0)
            if t.is_alive():
                self._terminate()
                t.join(3.0)
