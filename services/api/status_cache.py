"""The body of ``GET /robots/{id}/status``, rendered once and served many times.

A body is rendered (validated against :class:`services.api.schemas.RobotStatus`, then JSON) for a key: the
robot's update counter (+1 at every bus sample or liveliness change of that robot,
:meth:`services.api.bus_bridge.RobotStates.version_of`) and the store's write counter
(:attr:`services.api.store.Store.generation`: a mission added or ended, a map replaced). It is served while
the key is unchanged and for at most :data:`STATUS_TTL_S` seconds (its ``age_s`` fields are that much
behind at most). Nothing is computed per bus message: the bus callbacks only validate (rejections are
counted exactly) and keep the latest sample.
"""

from __future__ import annotations

import threading
import time
from typing import Any

from services.api.schemas import RobotStatus

STATUS_TTL_S = 0.05
Key = tuple[int, int]


def render(status: dict[str, Any]) -> bytes:
    """The JSON body FastAPI would send for ``status`` with ``response_model=RobotStatus`` (by alias)."""
    return RobotStatus.model_validate(status).model_dump_json(by_alias=True).encode()


class StatusCache:
    """Per robot: (key, render time, body). Thread-safe; a lookup takes no lock."""

    def __init__(self, ttl_s: float = STATUS_TTL_S) -> None:
        self.ttl_s = ttl_s
        self._bodies: dict[str, tuple[Key, float, bytes]] = {}
        self._lock = threading.Lock()
        self.hits = 0
        self.misses = 0

    def get(self, robot_id: str, key: Key) -> bytes | None:
        e = self._bodies.get(robot_id)  # one dict read: atomic
        if e is not None and e[0] == key and time.monotonic() - e[1] < self.ttl_s:
            self.hits += 1
            return e[2]
        self.misses += 1
        return None

    def put(self, robot_id: str, key: Key, rendered_at: float, body: bytes) -> None:
        """Keep ``body`` (rendered from the state of ``key``, taken at ``rendered_at``) unless a newer one is kept."""
        with self._lock:
            e = self._bodies.get(robot_id)
            if e is None or e[1] <= rendered_at:
                self._bodies[robot_id] = (key, rendered_at, body)
