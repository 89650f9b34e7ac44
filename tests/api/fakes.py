"""Test doubles for the bus side of the API (the routes and the store stay real)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from services.api.bus_bridge import NullBridge
from services.api.jobs import BuildResult
from shared.bus.messages import InitialPose, Pose, SnapshotReply, SnapshotRequest


class FakeBridge(NullBridge):
    """Implements services.api.bus_bridge.Bridge: states are fed by the test, publications recorded (as
    :class:`NullBridge` records them), and it says it is connected.

    ``localiser``: a published initial pose becomes the robot's pose at once (epoch + 1), as the localiser
    would publish it. ``snapshot_reply``: what the recorder answers (None: no recorder)."""

    def __init__(self, robots: tuple[str, ...] = ("walker1",), *, localiser: bool = False) -> None:
        super().__init__(robots)
        self.localiser = localiser
        self.snapshot_reply: SnapshotReply | None = None
        self.snapshot_requests: list[SnapshotRequest] = []

    @property
    def connected(self) -> bool:
        return True

    def publish_initial_pose(self, pose: InitialPose) -> None:
        super().publish_initial_pose(pose)
        if self.localiser:
            st = self.states.get(pose.robot_id)
            epoch = st.pose.epoch + 1 if st is not None and st.pose is not None else 1
            self.states.update(pose.robot_id, Pose(robot_id=pose.robot_id, seq=0, x_m=pose.x_m, y_m=pose.y_m,
                                                   theta_rad=pose.theta_rad, epoch=epoch))  # fmt: skip

    def request_snapshot(self, request: SnapshotRequest, timeout: float) -> SnapshotReply | None:
        self.snapshot_requests.append(request)
        return self.snapshot_reply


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


def shipped_bmap_target(fmap: Any, params: dict[str, Any], out_dir: Path, progress: Any) -> BuildResult:
    """A build-job target that "builds" in a moment: a copy of the shipped cross behavioural map (a real,
    readable artefact, so every later request on it behaves as after a real build)."""
    import shutil

    from services.api.bmap_access import summarise
    from shared.bmap.artefact import BehaviouralMap, default_bmap_path

    progress(0.5, "copying the shipped behavioural map")
    path = shutil.copyfile(default_bmap_path("cross"), out_dir / "bmap.npz")
    bm = BehaviouralMap.load(path)
    return BuildResult(filename="bmap.npz", map_hash=bm.map_hash, model_id=bm.model_id, summary=summarise(bm))
