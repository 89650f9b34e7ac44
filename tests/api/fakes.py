"""Test doubles for the bus side of the API (the routes and the store stay real)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from services.api.bus_bridge import RobotStates
from services.api.jobs import BuildResult
from shared.bus.messages import Message, Mission, MissionCancel


class FakeBridge:
    """Implements services.api.bus_bridge.Bridge: states are fed by the test, publications recorded."""

    def __init__(self, robots: tuple[str, ...] = ("walker1",)) -> None:
        self.states = RobotStates(robots)
        self.published: list[Message] = []

    @property
    def connected(self) -> bool:
        return True

    def publish_mission(self, mission: Mission) -> None:
        self.published.append(mission)

    def publish_cancel(self, cancel: MissionCancel) -> None:
        self.published.append(cancel)


def slow_target(fmap: Any, params: dict[str, Any], out_dir: Path, progress: Any) -> BuildResult:
    """A build-job target for plumbing tests: reports progress for ``params['seconds']`` s."""
    seconds = float(params.get("seed", 0)) / 10.0  # seed doubles as the duration (tenths of a second)
    steps = 10
    for i in range(steps):
        progress(i / steps, f"step {i + 1}/{steps}")
        time.sleep(seconds / steps)
    (out_dir / "artefact.txt").write_text(f"built for {fmap.name}\n")
    return BuildResult(filename="artefact.txt", map_hash=fmap.content_hash(), model_id="test", summary={"steps": steps})


def failing_target(fmap: Any, params: dict[str, Any], out_dir: Path, progress: Any) -> BuildResult:
    progress(0.3, "about to fail")
    raise RuntimeError("the builder could not cover the map")
