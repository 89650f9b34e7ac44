"""perception: the only publisher of ``obstacles`` — people around the walker, tracked, with ids.

At ``perception.rate_hz`` it polls its source (a plug-in, :mod:`services.perception.sources`: ``sim``,
``scan``, ``none`` or a registered one) for detections in the map frame, updates the constant-velocity
tracker (:class:`shared.guidance.tracking.Tracker`: ids, position and velocity with covariance; stale tracks
expire after ``perception.track_timeout_s``) and publishes every confirmed track as a
:class:`~shared.bus.messages.DynamicObstacle` (``ttl_s`` = ``perception.obstacle_ttl_s``, so the controller
forgets an obstacle soon after perception does). Bad input on its keys is rejected and counted by the bus;
detections beyond ``perception.max_detections`` per frame and tracks beyond ``perception.max_tracks`` are
dropped and counted (``perception.dropped``). It never commands anything.
"""

from __future__ import annotations

from services.base import Service
from services.perception.sources import Source, make_source
from shared.bus.messages import DynamicObstacle
from shared.guidance.tracking import Tracker, TrackerParams


class Perception(Service):
    name = "perception"

    def __init__(self, ctx) -> None:  # type: ignore[no-untyped-def]
        super().__init__(ctx)
        self.tick_hz_value = self.settings.perception.rate_hz
        self.tracker = Tracker(TrackerParams.from_settings(self.settings.perception))
        self.walls = self._walls()
        self.source: Source = make_source(self.settings, self.walls)
        self._dropped = 0
        self._expired = 0
        self.published = 0

    def period(self) -> float:
        return 1.0 / self.tick_hz_value

    def _walls(self):  # type: ignore[no-untyped-def]
        from shared.guidance.detour import WallCheck
        from shared.maps.loading import load_map

        try:
            return WallCheck(load_map(self.settings.maps.active))
        except Exception as exc:  # noqa: BLE001 - without a map: no occlusion by walls, no wall filter
            self.log.warning("no floor map %r (%s): walls neither occlude nor are filtered", self.settings.maps.active, exc)
            return None

    def setup(self) -> None:
        self.pub = self.bus.publisher(self.keys.obstacles, DynamicObstacle)
        self.source.setup(self.bus, self.counters)

    def tick(self, now: float) -> None:
        dets = self.source.poll(now)
        tr = self.tracker
        if dets is None:
            tr.expire(now)
        else:
            self.counters.inc("perception.frames")
            tr.update(dets, now)
        if tr.dropped > self._dropped:
            self.counters.inc("perception.dropped", tr.dropped - self._dropped)
            self._dropped = tr.dropped
        if tr.expired > self._expired:
            self.counters.inc("perception.expired", tr.expired - self._expired)
            self._expired = tr.expired
        for o in tr.obstacles(now, ttl_s=self.settings.perception.obstacle_ttl_s, robot_id=self.keys.robot_id,
                              source=self.source.name):  # fmt: skip
            self.pub.put(o)
            self.published += 1

    def info(self) -> dict[str, str]:
        return {"source": self.source.name, "tracks": str(len(self.tracker.confirmed())), "published": str(self.published),
                "walls": "map" if self.walls is not None else "none"}  # fmt: skip
