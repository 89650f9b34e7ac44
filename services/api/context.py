"""Everything a request handler needs, created once per app: settings, store, bus bridge, jobs,
caches, and the operations that combine them (map info, active behavioural map, planning)."""

from __future__ import annotations

import contextlib
import logging
import math
import secrets
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from services.api.bmap_access import BmapCache, geometry_key
from services.api.bus_bridge import Bridge
from services.api.jobs import JobManager
from services.api.plan_worker import PlanFailed, PlanJob, PlannedRoute, PlanWorker, plan_in_this_process
from services.api.status_cache import StatusCache, render
from services.api.store import ArtefactRecord, Conflict, MissionRecord, NotFound, Store, StoreError
from services.api.warmup import PlannerWarmup
from shared.bus.messages import InitialPose, MissionCancel, SnapshotRequest
from shared.maps.model import FloorMap, MapError
from shared.settings import Settings

log = logging.getLogger("humanav.api")

PLOT_LOCK = threading.Lock()  # matplotlib is not thread-safe
BRIEF_MAX_AGE_S = 1.0  # the status's mission summary is re-read at least this often
# One route plan at a time: planning is pure-Python CPU work under the GIL, so parallel plans are not faster,
# and each one more busy thread takes GIL turns from the event loop that answers the status
PLAN_SLOTS = 1


class ApiError(Exception):
    """An error with an HTTP status and a reason the user can act on."""

    def __init__(self, status: int, reason: str, kind: str | None = None) -> None:
        self.status = status
        self.reason = reason
        self.kind = kind
        super().__init__(reason)


def _api_error(exc: StoreError) -> ApiError:
    return ApiError(exc.status, exc.reason)


@dataclass
class ApiContext:
    settings: Settings
    store: Store
    bridge: Bridge
    jobs: JobManager
    bmaps: BmapCache = field(default_factory=BmapCache)
    started: float = field(default_factory=time.time)
    owns: list[Any] = field(default_factory=list)
    statuses: StatusCache = field(default_factory=StatusCache)
    status_renders: dict[str, Any] = field(default_factory=dict)  # robot → the asyncio future of its render
    planner: PlannerWarmup = field(default_factory=PlannerWarmup)
    plan_worker: PlanWorker | None = None  # api.plan_process: route plans in a worker process
    _briefs: dict[str, tuple[int, float, MissionRecord | None, str | None]] = field(default_factory=dict)
    _plan_slots: threading.BoundedSemaphore = field(default_factory=lambda: threading.BoundedSemaphore(PLAN_SLOTS))

    # ------------------------------------------------------------------ maps
    def map_or_404(self, map_id: str) -> FloorMap:
        try:
            return self.store.load_map(map_id)
        except StoreError as exc:
            raise _api_error(exc) from None

    def map_info(self, map_id: str) -> dict[str, Any]:
        rec = self.store.get_map(map_id)
        fmap = self.store.load_map(map_id)
        users = [m.robot_id for m in self.store.active_missions(map_id)]
        return {
            "id": rec.id, "name": rec.name, "content_hash": rec.content_hash, "source_format": rec.source_format,
            "bundled": rec.bundled, "version": rec.version, "bounds": [float(v) for v in fmap.bounds],
            "free_area_m2": round(float(fmap.free_area), 3), "obstacles": len(fmap.obstacles),
            "places": [{"name": p.name, "x": p.x, "y": p.y} for p in fmap.places],
            "danger_zones": [{"name": d.name, "ring": [list(v) for v in d.ring]} for d in fmap.danger_zones],
            "markers": len(fmap.markers), "active_bmap_id": rec.active_bmap_id, "in_use_by": users,
            "created_s": rec.created_s, "updated_s": rec.updated_s, "import_report": self.store.get_import_report(map_id),
        }  # fmt: skip

    def map_png(self, map_id: str) -> Path:
        rec = self.store.get_map(map_id)
        out = self.store.root / "cache" / f"map-{rec.content_hash[:20]}.png"
        if out.is_file():
            return out
        fmap = self.store.load_map(map_id)
        with PLOT_LOCK:
            import matplotlib

            matplotlib.use("Agg")
            import matplotlib.pyplot as plt

            from shared.maps.plot import plot_map

            fig, ax = plt.subplots(figsize=(7, 7))
            try:
                plot_map(fmap, ax)
                out = self._save_fig(fig, out)
            finally:
                plt.close(fig)
        return out

    def _save_fig(self, fig: Any, out: Path) -> Path:
        import io

        from shared.common.files import atomic_write

        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=100, bbox_inches="tight")
        return atomic_write(out, buf.getvalue(), tmp_dir=self.store.tmp_dir)

    # ------------------------------------------------------------------ behavioural maps
    def artefact_matches(self, art: ArtefactRecord, fmap: FloorMap) -> bool:
        return art.map_hash == fmap.content_hash() or art.summary.get("geometry_key") == geometry_key(fmap)

    def load_bmap(self, art: ArtefactRecord) -> Any:
        from shared.bmap.artefact import BehaviouralMapError

        try:
            return self.bmaps.load(self.store.root / art.path)
        except BehaviouralMapError as exc:
            raise ApiError(500, f"behavioural map {art.id} cannot be read: {exc}") from None

    def active_bmap(self, map_id: str, fmap: FloorMap) -> tuple[ArtefactRecord, Any]:
        rec = self.store.get_map(map_id)
        if rec.active_bmap_id is None:
            raise ApiError(
                409, f"map {map_id!r} has no behavioural map yet; build one with POST /maps/{map_id}/behavioural-maps",
                "no_bmap",
            )  # fmt: skip
        art = self.store.get_artefact(rec.active_bmap_id)
        if not self.artefact_matches(art, fmap):
            raise ApiError(
                409, f"the active behavioural map {art.id} of map {map_id!r} was built for other walls; build a new one "
                f"with POST /maps/{map_id}/behavioural-maps", "stale_bmap",
            )  # fmt: skip
        return art, self.load_bmap(art)

    def bmap_png(self, art: ArtefactRecord) -> Path:
        out = self.store.root / "cache" / f"{art.id}.png"
        if out.is_file():
            return out
        fmap = self.store.load_map(art.map_id)
        bmap = self.load_bmap(art)
        with PLOT_LOCK:
            import matplotlib

            matplotlib.use("Agg")
            import matplotlib.pyplot as plt

            from shared.bmap.plot import plot_behavioural_map

            fig, ax = plt.subplots(figsize=(8, 8))
            try:
                plot_behavioural_map(bmap, fmap, ax)
                out = self._save_fig(fig, out)
            finally:
                plt.close(fig)
        return out

    # ------------------------------------------------------------------ robots
    def robot_or_404(self, robot_id: str) -> Any:
        st = self.bridge.states.get(robot_id)
        if st is None or not (st.seen or st.configured):
            known = ", ".join(self.bridge.states.robots()) or "none"
            raise ApiError(404, f"unknown robot {robot_id!r}: not configured (api.robots) and never seen on the bus "
                                f"(known: {known})", "unknown_robot")
        return st

    def robot_map_id(self, robot_id: str, requested: str | None) -> str:
        if requested:
            return requested
        _cur, last_map = self.mission_brief(robot_id)
        if last_map is not None:
            return last_map
        if self.settings.api.default_map:
            return self.settings.api.default_map
        active = self.settings.maps.active
        return Path(active).stem if ("/" in active or "." in active) else active

    def mission_brief(self, robot_id: str) -> tuple[MissionRecord | None, str | None]:
        """(the active mission without its route, the map of the last mission if it still exists), cached
        until the store is written (:attr:`Store.generation`) and at most :data:`BRIEF_MAX_AGE_S` old."""
        gen, now = self.store.generation, time.monotonic()
        e = self._briefs.get(robot_id)
        if e is not None and e[0] == gen and now - e[1] < BRIEF_MAX_AGE_S:
            return e[2], e[3]
        cur, last_map = self.store.mission_brief(robot_id)
        if last_map is not None and not self.store.has_map(last_map):
            last_map = None
        if len(self._briefs) > 4096:  # robots only come from the configuration and the bus: a guard, not a policy
            self._briefs.clear()
        self._briefs[robot_id] = (gen, now, cur, last_map)
        return cur, last_map

    # ------------------------------------------------------------------ planner warm-up
    def start_warmup(self) -> None:
        """Warm the route planner for the configured robots' default maps in a background thread."""
        arts: dict[int, tuple[str, Any]] = {}  # id(fmap) → (map id, artefact) of the warm-up targets

        def targets() -> list[tuple[str, Any, Any, Any]]:
            out: dict[str, tuple[str, Any, Any, Any]] = {}
            for robot in self.settings.api.robots:
                map_id = self.robot_map_id(robot, None)
                if map_id in out:
                    continue
                try:
                    fmap = self.map_or_404(map_id)
                    art, bmap = self.active_bmap(map_id, fmap)
                except ApiError as exc:
                    log.info("no planner warm-up for map %r: %s", map_id, exc.reason)
                    continue
                out[map_id] = (self.planner.key(fmap, art.id), fmap, bmap, map_id)
                arts[id(fmap)] = (map_id, art)
            return list(out.values())

        def plan(fmap: Any, bmap: Any, start: tuple[float, float], goal: str) -> Any:
            map_id, art = arts[id(fmap)]  # with the worker: it loads the map, the classifier and the roadmap there
            return self.plan_route(map_id, fmap, art, bmap, start, goal, mission_id="warm-up", robot_id="warm-up")

        self.planner.start(targets, plan)

    def plan_route(self, map_id: str, fmap: Any, art: Any, bmap: Any, start: tuple[float, float], goal: Any, *,
                   mission_id: str, robot_id: str) -> PlannedRoute:
        """The route plan (the library's ``route_plan``): in the worker process (``api.plan_process``), else — or
        when the worker is lost — here, one at a time. Raises :class:`PlanFailed`."""
        job = PlanJob(map_file=str(self.store.map_path(self.store.get_map(map_id))), map_hash=fmap.content_hash(),
                      bmap_file=str(self.store.root / art.path), start=(float(start[0]), float(start[1])), goal=goal,
                      mission_id=mission_id, robot_id=robot_id,
                      goal_tolerance_m=self.settings.controller.goal_tolerance_m)  # fmt: skip

        def here() -> PlannedRoute:
            with self._plan_slots:
                return plan_in_this_process(job, fmap, bmap)

        return here() if self.plan_worker is None else self.plan_worker.plan(job, here)

    def set_destination(self, robot_id: str, body: Any) -> dict[str, Any]:
        st = self.robot_or_404(robot_id)
        map_id = self.robot_map_id(robot_id, body.map_id)
        fmap = self.map_or_404(map_id)
        if body.place is not None:
            try:
                fmap.place(body.place)
            except MapError as exc:
                raise ApiError(404, exc.reason, "unknown_place") from None
        if st.pose is None:
            raise ApiError(
                409, f"no pose known for robot {robot_id!r}: nothing has been received on humanav/{robot_id}/pose yet "
                "(is the localiser running?); a route is planned from the robot's current pose", "no_pose",
            )  # fmt: skip
        max_age = self.settings.api.pose_max_age_s
        age = time.monotonic() - st.pose_rx
        if max_age > 0 and age > max_age:
            raise ApiError(
                409, f"the last pose of robot {robot_id!r} is {age:.1f} s old (limit api.pose_max_age_s = {max_age:g} s); "
                "is the localiser running?", "stale_pose",
            )  # fmt: skip
        art, bmap = self.active_bmap(map_id, fmap)
        start = (float(st.pose.x_m), float(st.pose.y_m))
        goal: Any = body.place if body.place is not None else (float(body.x), float(body.y))
        mission_id = f"m-{time.strftime('%H%M%S')}-{secrets.token_hex(4)}"
        try:
            with self.planner.first_use(self.planner.key(fmap, art.id)):  # waits for a warm-up
                plan = self.plan_route(map_id, fmap, art, bmap, start, goal, mission_id=mission_id, robot_id=robot_id)
        except PlanFailed as exc:
            if exc.kind == "route":
                kind = exc.route_kind or "route"
                raise ApiError(404 if kind == "unknown_place" else 422, exc.message, kind) from None
            if exc.kind == "bmap":  # e.g. built with another classifier than the one installed
                raise ApiError(
                    409, f"the active behavioural map {art.id} of map {map_id!r} cannot be used: {exc.message} "
                    f"(POST /maps/{map_id}/behavioural-maps builds a new one)", "stale_bmap",
                ) from None
            raise ApiError(500, exc.message, "planner") from None
        mission = plan.mission
        if not mission.bmap_id:
            mission = mission.model_copy(update={"bmap_id": art.id[:128]})
        # publish first (the latency that matters), then record; a record that fails withdraws the mission
        self.bridge.publish_mission(mission)
        route = plan.route
        gx, gy = float(mission.goal_x_m), float(mission.goal_y_m)
        try:
            rec = self.store.add_mission(mission_id, robot_id, map_id, art.id, (gx, gy), body.place, route)
        except Exception:
            self.bridge.publish_cancel(MissionCancel(robot_id=robot_id, mission_id=mission_id))
            raise
        return self.mission_out(rec, start=start)

    def mission_out(self, rec: Any, start: tuple[float, float] | None = None) -> dict[str, Any]:
        return {
            "mission_id": rec.id, "robot_id": rec.robot_id, "map_id": rec.map_id, "bmap_id": rec.bmap_id,
            "state": rec.state, "goal": {"x": rec.goal_x, "y": rec.goal_y}, "place": rec.place,
            "start": {"x": start[0], "y": start[1]} if start else None, "route": rec.route, "created_s": rec.created_s,
        }  # fmt: skip

    def cancel_destination(self, robot_id: str) -> dict[str, Any]:
        self.robot_or_404(robot_id)
        cur = self.store.current_mission(robot_id)
        if cur is None:
            raise ApiError(409, f"robot {robot_id!r} has no active mission to cancel", "no_mission")
        self.bridge.publish_cancel(MissionCancel(robot_id=robot_id, mission_id=cur.id))
        self.store.end_mission(cur.id, "cancelled")
        return {"mission_id": cur.id, "robot_id": robot_id, "state": "cancelled"}

    def set_pose(self, robot_id: str, body: Any) -> tuple[bool, dict[str, Any]]:
        """Validate an initial pose against the robot's map and publish it (InitialPose on ``pose/initial``);
        wait up to ``api.pose_confirm_s`` for the localiser's first pose from it. (taken, response body)."""
        from shared.common.angles import wrap

        st = self.robot_or_404(robot_id)
        map_id = self.robot_map_id(robot_id, body.map_id)
        fmap = self.map_or_404(map_id)
        cur = self.store.current_mission(robot_id)
        if cur is not None:
            raise ApiError(
                409, f"robot {robot_id!r} is on mission {cur.id}: a new pose now would jump the guidance's reference; "
                f"cancel the mission first (DELETE /robots/{robot_id}/destination)", "mission_active",
            )  # fmt: skip
        problem = fmap.position_problem(float(body.x), float(body.y))
        if problem is not None:
            raise ApiError(422, f"cannot put the walker there: {problem}", "bad_pose")
        theta = wrap(float(body.theta))
        before = st.pose.epoch if st.pose is not None else None
        self.bridge.publish_initial_pose(InitialPose(robot_id=robot_id, x_m=float(body.x), y_m=float(body.y), theta_rad=theta,
                                                     map_hash=fmap.content_hash(), source="api"))  # fmt: skip
        deadline = time.monotonic() + self.settings.api.pose_confirm_s
        taken = False
        while True:
            now = self.bridge.states.get(robot_id)
            p = now.pose if now is not None else None
            if p is not None and (before is None or p.epoch != before):
                taken = True
                break
            if time.monotonic() >= deadline:
                break
            time.sleep(0.01)
        now = self.bridge.states.get(robot_id)
        p = now.pose if now is not None else None
        pose = None if p is None else {"x": float(p.x_m), "y": float(p.y_m), "theta": float(p.theta_rad),
                                       "age_s": round(time.monotonic() - now.pose_rx, 3)}  # fmt: skip
        detail = (f"the localiser took the pose (epoch {p.epoch})" if taken and p is not None else
                  f"published on humanav/{robot_id}/pose/initial; no pose from it within {self.settings.api.pose_confirm_s:g} s "
                  "(is the localiser running, on this map? it counts rejections in its status: initial_pose.rejected.*)")
        return taken, {"robot_id": robot_id, "map_id": map_id, "x": float(body.x), "y": float(body.y), "theta": theta,
                       "taken": taken, "pose": pose, "detail": detail}  # fmt: skip

    def snapshot(self, robot_id: str, body: Any) -> dict[str, Any]:
        """Ask the recorder for an incident snapshot (its ring buffer to a file)."""
        self.robot_or_404(robot_id)
        timeout = self.settings.api.snapshot_timeout_s
        reply = self.bridge.request_snapshot(SnapshotRequest(robot_id=robot_id, reason=body.reason, note=body.note), timeout)
        if reply is None:
            raise ApiError(
                503, f"no recorder answered on humanav/{robot_id}/record/snapshot within {timeout:g} s: start one with "
                "`humanav up --record`, `humanav record` or `docker compose --profile record up`", "no_recorder",
            )  # fmt: skip
        if reply.error:
            raise ApiError(409, f"the recorder did not take a snapshot: {reply.error}", "snapshot_refused")
        return {"robot_id": robot_id, "path": reply.path, "messages": reply.messages, "start_s": reply.start_s,
                "end_s": reply.end_s}  # fmt: skip

    def robot_status(self, robot_id: str) -> dict[str, Any]:
        from services import registry

        st = self.robot_or_404(robot_id)
        now = time.monotonic()
        d, c, m, p = st.diag, st.confidence, st.motor, st.pose
        cur, _last_map = self.mission_brief(robot_id)
        services = {s.name: s.name in st.services for s in registry.SERVICES}
        services.update({s: True for s in st.services})

        def fin(v: float) -> float:
            return float(v) if math.isfinite(v) else 0.0

        return {
            "robot_id": robot_id,
            "configured": st.configured,
            "seen": st.seen,
            "pose": None if p is None else {
                "x": fin(p.x_m), "y": fin(p.y_m), "theta": fin(p.theta_rad), "v": fin(p.v_mps),
                "age_s": round(now - st.pose_rx, 3),
            },
            "cell": None if d is None or d.cell_ix < 0 else {"ix": d.cell_ix, "iy": d.cell_iy},
            "ref_class": None if d is None else d.ref_class,
            "confidence": None if c is None else {
                "left": c.p_left, "right": c.p_right, "straight": c.p_straight, "age_s": round(now - st.confidence_rx, 3),
            },
            "epsilon": None if d is None else d.epsilon,
            "lambda": None if d is None else d.lambda_,
            "torques": None if d is None and m is None else {
                "command_left_nm": d.torque_left_nm if d else 0.0, "command_right_nm": d.torque_right_nm if d else 0.0,
                "applied_left_nm": m.applied_left_nm if m else 0.0, "applied_right_nm": m.applied_right_nm if m else 0.0,
            },
            "mode": None if d is None else d.mode,
            "reason": None if d is None else d.reason,
            "in_danger_zone": None if d is None else d.in_danger_zone,
            "deviation_m": None if d is None else d.deviation_m,
            "motor_state": None if m is None else m.state,
            "mission": None if cur is None else {
                "mission_id": cur.id, "map_id": cur.map_id, "goal": {"x": cur.goal_x, "y": cur.goal_y}, "place": cur.place,
            },
            "services": services,
            "map_id": self.robot_map_id(robot_id, None),
        }  # fmt: skip

    def status_key(self, robot_id: str) -> tuple[int, int] | None:
        v = self.bridge.states.version_of(robot_id)
        return None if v is None else (v, self.store.generation)

    def cached_status(self, robot_id: str) -> bytes | None:
        """The rendered status if one is still valid (no lock, no store access: fit for the event loop)."""
        key = self.status_key(robot_id)
        return None if key is None else self.statuses.get(robot_id, key)

    def status_body(self, robot_id: str) -> bytes:
        """Render (and cache) the status; ApiError 404 for an unknown robot."""
        key, t = self.status_key(robot_id), time.monotonic()
        body = render(self.robot_status(robot_id))
        if key is not None:
            self.statuses.put(robot_id, key, t, body)
        return body

    # ------------------------------------------------------------------ lifecycle
    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.jobs.shutdown()
        if self.plan_worker is not None:
            with contextlib.suppress(Exception):
                self.plan_worker.close()
        for o in self.owns:
            with contextlib.suppress(Exception):
                o.close()


__all__ = ["ApiContext", "ApiError", "Conflict", "NotFound"]
