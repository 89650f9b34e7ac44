"""Test-only services (started through the harness as real processes)."""

from __future__ import annotations

from services.base import Service
from shared.bus.messages import Heartbeat, SimEvent


class Echo(Service):
    """Re-publishes every SimEvent it receives on ``sim/event/echo`` (a subscriber for bus tests)."""

    name = "echo"

    def setup(self) -> None:
        self.out = self.bus.publisher(self.keys.sim_event + "/echo", SimEvent)
        self.bus.subscribe(self.keys.sim_event, SimEvent, self.out.put)
        self.bus.subscribe(self.keys.heartbeat("nobody"), Heartbeat, lambda m: None)
