"""localiser: EKF over odometry (paper eq. 1) and floor ArUco marker fixes → pose.

Subscribes ``odometry``, ``markers`` and ``pose/initial``; publishes each pose (x, y, θ, covariance,
v, ω) once per odometry sample, carrying the odometry sequence number and stamp so the
controller's command can be traced back to the sample it was computed from: first on ``pose/control``
(the controller alone reads it), then, ``localiser.public_pose_delay_s`` later from a thread of its own, the
same message on ``pose`` (the reconstructor, perception, the API, recorders): their work on it no longer
competes for the CPU with the controller's on the control chain. Markers come
from the active map (``maps.active``); the initial pose from ``localiser.initial_pose``,
the first marker sighting, or an :class:`InitialPose` on ``pose/initial`` (``POST
/robots/{id}/pose``); no pose is published before one of them.

An initial pose from the bus resets the filter (pose, covariance from its sigmas) and the pose
history, and starts a new ``Pose.epoch`` (the reconstructor restarts its path on it). It is rejected
and counted (``rejected.pose/initial``, ``initial_pose.rejected.<why>``), never taken, when it is
older than ``localiser.initial_pose_max_age_s`` or as far in the future, for another map
(``map_hash``), or not in the map's free space.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque

import zenoh

from services.base import Service
from shared.bus.delayed import DelayedPublisher
from shared.bus.messages import InitialPose, MarkerObservation, Odometry, Pose, PoseHistory, encode
from shared.common.angles import wrap
from shared.guidance.localisation import EKFParams, MarkerEKF


class Localiser(Service):
    name = "localiser"

    def setup(self) -> None:
        from shared.maps.loading import load_map

        s = self.settings
        fmap = self.fmap = load_map(s.maps.active)
        self.map_hash = fmap.content_hash()
        markers = {m.id: (m.x, m.y, m.theta) for m in fmap.markers}
        self.ekf = MarkerEKF(
            EKFParams(rear_track_m=s.walker.rear_track_m, odom_sigma_m=s.localiser.odom_sigma_m,
                      odom_sigma_rad=s.localiser.odom_sigma_rad, gate_chi2=s.localiser.gate_chi2),
            markers,
        )  # fmt: skip
        if s.localiser.initial_pose is not None:
            self.ekf.init(*s.localiser.initial_pose, sigma=0.02)
        self._lock = threading.Lock()
        w = s.walker
        self._per_tick = 2 * math.pi * w.rear_wheel_radius_m / w.encoder_ticks_per_rev
        self._ticks: tuple[int, int] | None = None
        self._odom_seq = -1
        self._seq = 0
        self._v = 0.0
        self._w = 0.0
        self.epoch = 0
        self.history: deque[tuple[float, float, float, float]] = deque()
        # the controller's copy first; everyone else's localiser.public_pose_delay_s later, from a thread (DelayedPublisher)
        self.pub_control = self.bus.publisher(self.keys.control_pose, Pose)
        self.pub = DelayedPublisher(self.bus.publisher(self.keys.pose, Pose), s.localiser.public_pose_delay_s,
                                    name="public-pose")  # fmt: skip
        self.bus.queryable(self.keys.pose_history, self.on_history_query)
        self.bus.subscribe(self.keys.odometry, Odometry, self.on_odometry)
        self.bus.subscribe(self.keys.markers, MarkerObservation, self.on_marker)
        self.bus.subscribe(self.keys.initial_pose, InitialPose, self.on_initial_pose)
        self.log.info("map %s with %d markers; initial pose %s", fmap.name, len(markers), s.localiser.initial_pose)
        if not markers and s.localiser.initial_pose is None:
            self.log.warning("map %s has no floor markers and localiser.initial_pose is unset: no pose until one is "
                             "set (POST /robots/%s/pose, the web page's 'Set pose', or an InitialPose on %s)",
                             fmap.name, self.keys.robot_id, self.keys.initial_pose)  # fmt: skip

    def initial_pose_problem(self, m: InitialPose, now: float) -> tuple[str, str] | None:
        """(counter, reason) when an initial pose from the bus must not be taken; None when it may."""
        max_age = self.settings.localiser.initial_pose_max_age_s
        age = now - m.stamp_s
        if age > max_age:
            return "old", f"{age:.1f} s old (limit localiser.initial_pose_max_age_s = {max_age:g} s)"
        if age < -max_age:
            return "future", f"stamped {-age:.1f} s in the future"
        if m.map_hash and m.map_hash != self.map_hash:
            return "map", f"for map {m.map_hash[:12]}…, the localiser is on {self.fmap.name} ({self.map_hash[:12]}…)"
        where = self.fmap.position_problem(m.x_m, m.y_m)
        if where is not None:
            return "position", where
        return None

    def on_initial_pose(self, m: InitialPose) -> None:
        problem = self.initial_pose_problem(m, time.time())
        if problem is not None:
            self.counters.inc("rejected.pose/initial")
            self.counters.inc(f"initial_pose.rejected.{problem[0]}")
            self.log.warning("initial pose (%.2f, %.2f, %.2f) from %s rejected: %s", m.x_m, m.y_m, m.theta_rad,
                             m.source or "?", problem[1])  # fmt: skip
            return
        with self._lock:
            self.ekf.init(m.x_m, m.y_m, wrap(m.theta_rad), sigma=m.sigma_m, sigma_theta=m.sigma_rad)
            self.history.clear()
            self.epoch += 1
        self.counters.inc("initial_pose.accepted")
        self.log.info("initial pose (%.2f, %.2f, %.2f) from %s taken (epoch %d)", m.x_m, m.y_m, m.theta_rad,
                      m.source or "?", self.epoch)  # fmt: skip

    def increments(self, o: Odometry) -> tuple[float, float, float]:
        """Wheel travel since the last sample used, and its duration. With cumulative encoder
        ticks a dropped odometry message loses no travel (the next one carries it)."""
        dl, dr, dt = o.d_left_m, o.d_right_m, o.dt_s
        if self.settings.localiser.use_ticks and self._ticks is not None and o.seq > self._odom_seq:
            missed = o.seq - self._odom_seq - 1
            dl = (o.ticks_left - self._ticks[0]) * self._per_tick
            dr = (o.ticks_right - self._ticks[1]) * self._per_tick
            if missed > 0:
                self.counters.inc("odometry.gaps")
                dt = o.dt_s * (missed + 1)
        self._ticks = (o.ticks_left, o.ticks_right)
        self._odom_seq = max(self._odom_seq, o.seq)
        return dl, dr, dt

    def on_odometry(self, o: Odometry) -> None:
        with self._lock:
            if o.seq <= self._odom_seq and self._ticks is not None:
                if o.seq == 0 or o.seq < self._odom_seq - 50:  # the motor bridge restarted
                    self.counters.inc("odometry.restarts")
                    self._ticks, self._odom_seq = None, o.seq - 1
                else:
                    self.counters.inc("odometry.out_of_order")
                    return
            dl, dr, dt = self.increments(o)
            d, dth = self.ekf.predict(dl, dr)
            k = min(1.0, dt / 0.05)  # light low-pass on the velocities
            self._v += k * (d / dt - self._v)
            self._w += k * (dth / dt - self._w)
            if not self.ekf.initialised:
                self.counters.inc("waiting_for_fix")
                return
            x, y, th = self.ekf.pose
            cov = self.ekf.cov()
            seq = self._seq
            self._seq += 1
            v, w = self._v, self._w
            epoch = self.epoch
        pose = Pose(robot_id=self.keys.robot_id, seq=seq, x_m=x, y_m=y, theta_rad=th, cov=cov,
                    v_mps=max(-20.0, min(20.0, v)), omega_rps=max(-50.0, min(50.0, w)),
                    odom_seq=o.seq, odom_stamp_s=o.stamp_s, epoch=epoch)  # fmt: skip
        self.pub_control.put(pose)
        self.pub.put(pose)
        with self._lock:
            h = self.history
            if not h or math.hypot(x - h[-1][1], y - h[-1][2]) >= 0.02:  # thin: ≥ 2 cm apart
                h.append((pose.stamp_s, x, y, th))
            horizon = pose.stamp_s - self.settings.localiser.history_s
            while h and h[0][0] < horizon:
                h.popleft()

    def on_history_query(self, query: zenoh.Query) -> None:
        """Recent poses (``localiser.history_s``), so a restarted reconstructor refills its path at once."""
        with self._lock:
            h = list(self.history)
        msg = PoseHistory(robot_id=self.keys.robot_id, t_s=[p[0] for p in h], x_m=[p[1] for p in h],
                          y_m=[p[2] for p in h], theta_rad=[p[3] for p in h])  # fmt: skip
        query.reply(self.keys.pose_history, encode(msg))
        self.counters.inc("received.pose/history")

    def on_marker(self, m: MarkerObservation) -> None:
        with self._lock:
            ok = self.ekf.update_marker(m.marker_id, m.dx_m, m.dy_m, m.dtheta_rad, m.sigma_m, m.sigma_rad)
        self.counters.inc("markers.accepted" if ok else "markers.rejected")

    def teardown(self) -> None:
        self.pub.undeclare()  # stops the public pose's thread

    def info(self) -> dict[str, str]:
        x, y, th = self.ekf.pose
        return {"initialised": str(self.ekf.initialised), "x": f"{x:.3f}", "y": f"{y:.3f}", "theta": f"{th:.3f}",
                "markers_accepted": str(self.ekf.accepted), "markers_rejected": str(self.ekf.rejected),
                "epoch": str(self.epoch), "map": self.fmap.name}  # fmt: skip
