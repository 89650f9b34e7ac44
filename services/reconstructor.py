"""reconstructor: pose stream → the live path's latest window (5×n) and its arc length.

Wraps shared.behaviour.reconstruction.PathReconstructor (drop points < 5 cm apart, smoothing that
keeps turns, arc-length resampling at δs, θ and κ). The path restarts on a new mission,
a cancelled one, a new pose epoch (the localiser took an initial pose: ``Pose.epoch``), or a pose
jump larger than ``localiser.jump_threshold_m``. Each window
carries the odometry sequence number and stamp of the pose that completed it.
"""

from __future__ import annotations

import math
import threading

from services.base import Service
from shared.bus.messages import DecodeError, Mission, MissionCancel, PathWindow, Pose, PoseHistory, decode


class Reconstructor(Service):
    name = "reconstructor"

    def setup(self) -> None:
        from shared.behaviour.reconstruction import PathReconstructor

        w = self.settings.windows
        self._lock = threading.Lock()
        self.rec = PathReconstructor(n=w.n, ds=w.ds_m)
        self.mission_id: str | None = None
        self.last_xy: tuple[float, float] | None = None
        self.epoch: int | None = None
        self.seq = 0
        self.resets = 0
        self.pub = self.bus.publisher(self.keys.window, PathWindow)
        self.prefill()
        self.bus.subscribe(self.keys.pose, Pose, self.on_pose)
        self.bus.subscribe(self.keys.mission, Mission, self.on_mission)
        self.bus.subscribe(self.keys.mission_cancel, MissionCancel, self.on_cancel)

    def prefill(self) -> None:
        """After a (re)start, rebuild the live path from the localiser's recent poses, so guidance
        does not wait for n·δs of new walking. Skipped when no localiser answers."""
        try:
            replies = list(self.bus.session.get(self.keys.pose_history, timeout=1.0))
        except Exception as exc:  # noqa: BLE001
            self.log.info("no pose history (%s)", exc)
            return
        for r in replies:
            if r.ok is None:
                continue
            try:
                h = decode(r.ok.payload.to_bytes(), PoseHistory)
            except DecodeError:
                self.counters.inc("rejected.pose/history")
                continue
            if h.robot_id != self.keys.robot_id:
                self.counters.inc("rejected.pose/history")
                continue
            with self._lock:
                for t, x, y, th in zip(h.t_s, h.x_m, h.y_m, h.theta_rad, strict=True):
                    self.rec.push(t, x, y, th)
                    self.last_xy = (x, y)
            self.counters.inc("prefilled")
            self.log.info("path refilled from %d recent poses", len(h.t_s))
            return

    def reset(self, why: str) -> None:
        self.rec.reset()
        self.last_xy = None
        self.resets += 1
        self.counters.inc(f"resets.{why}")

    def on_mission(self, m: Mission) -> None:
        with self._lock:
            if m.mission_id != self.mission_id:
                self.mission_id = m.mission_id
                self.reset("mission")

    def on_cancel(self, m: MissionCancel) -> None:
        with self._lock:
            if self.mission_id is not None and m.mission_id in (self.mission_id, "*"):
                self.mission_id = None
                self.reset("cancel")

    def on_pose(self, p: Pose) -> None:
        with self._lock:
            if self.epoch is not None and p.epoch != self.epoch:
                self.reset("initial_pose")  # the localiser was reset: the walker is somewhere else now
            self.epoch = p.epoch
            if self.last_xy is not None:
                jump = math.hypot(p.x_m - self.last_xy[0], p.y_m - self.last_xy[1])
                if jump > self.settings.localiser.jump_threshold_m:
                    self.reset("jump")
            self.last_xy = (p.x_m, p.y_m)
            win = self.rec.push(p.stamp_s, p.x_m, p.y_m, p.theta_rad)
            if win is None:
                return
            seq = self.seq
            self.seq += 1
            msg = PathWindow(
                robot_id=self.keys.robot_id, seq=seq, n=int(win.features.shape[1]),
                features=[float(v) for v in win.features.reshape(-1)], s_m=float(win.s), t_s=float(win.t),
                x_m=float(win.x), y_m=float(win.y), mission_id=self.mission_id, odom_seq=p.odom_seq,
                odom_stamp_s=p.odom_stamp_s,
            )  # fmt: skip
        self.pub.put(msg)

    def info(self) -> dict[str, str]:
        return {"mission": self.mission_id or "", "resets": str(self.resets), "windows": str(self.seq)}
