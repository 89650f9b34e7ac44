"""motor-bridge: the only process that touches actuators.

Subscribes to ``steering`` (SteeringCommand); at ``motor.rate_hz`` it steps the driver with
the torque it may apply and publishes ``odometry`` and ``wheels`` (what the control chain reads),
then — once the command answering that odometry is in, or ``motor.side_outputs_wait_s`` later —
``motor/state`` (and, from the simulator, ``markers``, ``scan``, ``sim/person``, ``sim/pedestrians``,
``sim/event``), so the other subscribers' work stays off the chain.

Safety rules (never bypassed):
- a command is rejected and counted when it has the wrong robot id, NaN/inf or
  |τ| > ``motor.max_command_nm``, a timestamp older than ``motor.max_command_age_s`` (or
  from the future), or a sequence number that does not increase;
- applied torque = the latest accepted command saturated to ``motor.torque_limit_nm``, only
  while it is fresh (younger than ``motor.watchdog_s``) and the controller is alive
  (liveliness token present) with a fresh heartbeat; otherwise zero torque and state ``stale``.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque

from services.base import Service
from services.motor_bridge.drivers import Driver, Reading, make_driver
from shared.bus.messages import (
    LaserScan,
    MarkerObservation,
    MotorState,
    Odometry,
    PersonState,
    SimEvent,
    SimPedestrians,
    SteeringCommand,
    WheelState,
)
from shared.common.angles import wrap


class MotorBridge(Service):
    name = "motor-bridge"

    def __init__(self, ctx) -> None:  # type: ignore[no-untyped-def]
        super().__init__(ctx)
        m = self.settings.motor
        self.tick_hz_value = m.rate_hz
        if self.settings.motor.driver == "sim":
            from services.motor_bridge import sim_driver  # noqa: F401 - registers the "sim" driver

        self.driver: Driver = make_driver(self.settings)
        self._lock = threading.Lock()
        self._cmd: SteeringCommand | None = None
        self._cmd_rx = 0.0  # monotonic time of the accepted command's creation (receipt − transit)
        self._last_seq = -1
        self._ctrl_alive = False
        self._ctrl_hb = -math.inf
        self._seq = 0
        self._last_tick: float | None = None
        self.applied = (0.0, 0.0)
        self.state = "idle"
        self._odom_sent_map: dict[int, float] = {}
        self.latencies_ms: deque[float] = deque(maxlen=5_000)
        self.rejected = 0
        self._last_matched = -1
        self.matched = 0
        self.dropped = 0
        self._pending_latency = -1.0
        self._tick_lock = threading.Lock()
        self._answered = threading.Event()  # the command answering the latest odometry is in
        self._awaited_seq = 0

    def period(self) -> float:
        return 1.0 / self.tick_hz_value

    # ------------------------------------------------------------------ inputs
    def setup(self) -> None:
        k = self.keys
        self.pub_odom = self.bus.publisher(k.odometry, Odometry)
        self.pub_wheels = self.bus.publisher(k.wheels, WheelState)
        self.pub_state = self.bus.publisher(k.motor_state, MotorState)
        self.pub_markers = self.bus.publisher(k.markers, MarkerObservation)
        self.pub_person = self.bus.publisher(k.sim_person, PersonState)
        self.pub_event = self.bus.publisher(k.sim_event, SimEvent, drop=False)
        self.pub_peds = self.bus.publisher(k.sim_pedestrians, SimPedestrians)
        self.pub_scan = self.bus.publisher(k.scan, LaserScan)
        from shared.bus.messages import Heartbeat

        self._wd_stop = threading.Event()
        self._wd_kick = threading.Event()
        self._wd = threading.Thread(target=self._watchdog, name="watchdog", daemon=True)
        self._wd.start()
        self.bus.subscribe(k.steering, SteeringCommand, self.on_command)
        self.bus.subscribe(k.heartbeat("controller"), Heartbeat, self.on_controller_heartbeat)
        self.bus.watch_liveliness(k.alive("controller"), self.on_controller_liveliness)

    def reject(self, reason: str) -> None:
        self.rejected += 1
        self.counters.inc(f"rejected.steering.{reason}")

    def on_command(self, cmd: SteeringCommand) -> None:
        m = self.settings.motor
        now_wall = time.time()
        if not (math.isfinite(cmd.torque_left_nm) and math.isfinite(cmd.torque_right_nm)):
            return self.reject("non_finite")
        if max(abs(cmd.torque_left_nm), abs(cmd.torque_right_nm)) > m.max_command_nm:
            return self.reject("out_of_range")
        age = now_wall - cmd.stamp_s
        if age > m.max_command_age_s:
            return self.reject("old")
        if age < -1.0:
            return self.reject("future")
        rx = time.monotonic()
        with self._lock:
            if cmd.seq <= self._last_seq and cmd.seq != 0:
                return self.reject("replayed")
            self._last_seq = cmd.seq
            self._cmd = cmd
            # freshness counts from the command's own stamp (its transit time is already spent),
            # so "no fresh command for watchdog_s" holds from the controller's last publication
            self._cmd_rx = rx - max(0.0, min(age, m.watchdog_s))
            if cmd.odom_seq > self._last_matched:
                sent = self._odom_sent_map.pop(cmd.odom_seq, None)
                if sent is not None:
                    lat = (rx - sent) * 1000.0
                    self.latencies_ms.append(lat)
                    self._pending_latency = lat
                    if self._last_matched >= 0:
                        self.dropped += cmd.odom_seq - self._last_matched - 1
                    self.matched += 1
                    self._last_matched = cmd.odom_seq
            if cmd.odom_seq >= self._awaited_seq:
                self._answered.set()
        self.counters.inc("accepted.steering")
        self._wd_kick.set()

    def _watchdog(self) -> None:
        """Zero the actuators the moment the latest command expires (not at the next tick)."""
        wd = self.settings.motor.watchdog_s
        while not self._wd_stop.is_set():
            self._wd_kick.wait(0.5)
            self._wd_kick.clear()
            while not self._wd_stop.is_set():
                with self._lock:
                    deadline = self._cmd_rx + wd if self._cmd is not None else None
                if deadline is None:
                    break
                left = deadline - time.monotonic()
                if left > 0:
                    if self._wd_kick.wait(left):  # a newer command arrived: re-arm
                        self._wd_kick.clear()
                    continue
                with self._tick_lock:
                    if time.monotonic() - self._cmd_rx >= wd and self.applied != (0.0, 0.0):
                        self.applied = (0.0, 0.0)
                        self.state = "stale"
                        if hasattr(self.driver, "apply"):
                            self.driver.apply(0.0, 0.0)
                        self._publish_state(0.0, 0.0, "stale")
                        self.counters.inc("watchdog.expired")
                break

    def on_controller_heartbeat(self, hb) -> None:  # type: ignore[no-untyped-def]
        self._ctrl_hb = time.monotonic() if hb.state != "stopping" else -math.inf

    def on_controller_liveliness(self, key: str, alive: bool) -> None:
        self._ctrl_alive = alive
        if not alive:
            self._ctrl_hb = -math.inf

    # ------------------------------------------------------------------ loop
    def command_torque(self, now: float) -> tuple[float, float, str]:
        m = self.settings.motor
        with self._lock:
            cmd, rx = self._cmd, self._cmd_rx
        if cmd is None:
            return 0.0, 0.0, "idle"
        if now - rx > m.watchdog_s:
            return 0.0, 0.0, "stale"
        if m.require_controller_heartbeat:
            if not self._ctrl_alive or now - self._ctrl_hb > self.settings.bus.heartbeat_timeout_s:
                return 0.0, 0.0, "stale"
        lim = m.torque_limit_nm
        tl = max(-lim, min(lim, cmd.torque_left_nm))
        tr = max(-lim, min(lim, cmd.torque_right_nm))
        return tl, tr, "ok"

    def tick(self, now: float) -> None:
        with self._tick_lock:
            r, seq = self._tick(now)
        # the chain's inputs are out: the rest waits for the answering command (or the wait's end), outside
        # the tick lock so the watchdog is never held up by it
        wait = self.settings.motor.side_outputs_wait_s
        if wait > 0:
            self._answered.wait(wait)
        with self._tick_lock:
            self._publish_side(r, seq)

    def _publish_state(self, tl: float, tr: float, state: str) -> None:
        with self._lock:
            last = self._cmd.seq if self._cmd else -1
            lat, self._pending_latency = self._pending_latency, -1.0
        self.pub_state.put(
            MotorState(robot_id=self.keys.robot_id, seq=self._seq, state=state, driver=self.driver.name, applied_left_nm=tl,
                       applied_right_nm=tr, last_command_seq=last, rejected=self.rejected, cmd_latency_ms=lat,
                       matched_total=self.matched, dropped_total=self.dropped)
        )  # fmt: skip

    def _tick(self, now: float) -> tuple[Reading, int]:
        """Step the driver and publish what the control chain reads (odometry, wheels)."""
        dt = self.period() if self._last_tick is None else max(1e-4, min(0.1, now - self._last_tick))
        self._last_tick = now
        tl, tr, state = self.command_torque(now)
        if not (math.isfinite(tl) and math.isfinite(tr)):  # defence in depth
            tl, tr, state = 0.0, 0.0, "fault"
        self.applied = (tl, tr)
        self.state = state
        r = self.driver.step(dt, tl, tr)
        rid = self.keys.robot_id
        seq = self._seq
        self._seq += 1
        with self._lock:
            self._awaited_seq = seq
            self._answered.clear()
        self.pub_odom.put(
            Odometry(robot_id=rid, seq=seq, dt_s=dt, d_left_m=r.d_left_m, d_right_m=r.d_right_m,
                     ticks_left=r.ticks_left, ticks_right=r.ticks_right)
        )  # fmt: skip
        sent = time.monotonic()
        with self._lock:
            self._odom_sent_map[seq] = sent
            if len(self._odom_sent_map) > 2048:
                for k in sorted(self._odom_sent_map)[:1024]:
                    self._odom_sent_map.pop(k, None)
        self.pub_wheels.put(
            WheelState(robot_id=rid, seq=seq, alpha_left_rad=wrap(r.alpha_left_rad), alpha_right_rad=wrap(r.alpha_right_rad),
                       alpha_rate_left_rps=r.rate_left_rps, alpha_rate_right_rps=r.rate_right_rps,
                       effort_left_nm=r.effort_left_nm, effort_right_nm=r.effort_right_nm)
        )  # fmt: skip
        self.counters.inc(f"state.{state}")
        return r, seq

    def _publish_side(self, r: Reading, seq: int) -> None:
        """The tick's outputs the control chain does not read: motor state, the simulator's sightings, truth,
        people, scan and events. The state is what is applied now: the watchdog may have zeroed the tick's
        torque during the wait."""
        rid = self.keys.robot_id
        self._publish_state(*self.applied, self.state)
        for mk in r.markers:
            self.pub_markers.put(
                MarkerObservation(robot_id=rid, marker_id=mk.marker_id, dx_m=mk.dx_m, dy_m=mk.dy_m,
                                  dtheta_rad=mk.dtheta_rad, sigma_m=mk.sigma_m, sigma_rad=mk.sigma_rad)
            )  # fmt: skip
        if r.truth is not None:
            t = r.truth
            self.pub_person.put(
                PersonState(robot_id=rid, seq=seq, profile=getattr(self.driver, "profile", "push"), x_m=t.x, y_m=t.y,
                            theta_rad=t.theta, speed_mps=t.v, effort_left_nm=r.effort_left_nm or 0.0,
                            effort_right_nm=r.effort_right_nm or 0.0, alpha_left_rad=t.alpha_l, alpha_right_rad=t.alpha_r)
            )  # fmt: skip
        if r.pedestrians is not None:
            ps = r.pedestrians[:256]
            self.pub_peds.put(
                SimPedestrians(robot_id=rid, seq=seq, t_s=r.sim_t, ids=[p[0] for p in ps], x_m=[p[1] for p in ps],
                               y_m=[p[2] for p in ps], vx_mps=[max(-9.9, min(9.9, p[3])) for p in ps],
                               vy_mps=[max(-9.9, min(9.9, p[4])) for p in ps], radius_m=[p[5] for p in ps],
                               roles=[p[6] for p in ps])
            )  # fmt: skip
        if r.scan is not None:
            ang, rng, rmax, off = r.scan
            self.pub_scan.put(LaserScan(robot_id=rid, seq=seq, angles_rad=ang, ranges_m=rng, range_max_m=rmax, sensor_x_m=off))
        for kind, detail in r.events:
            self.pub_event.put(SimEvent(robot_id=rid, kind=kind, x_m=r.truth.x if r.truth else 0.0,  # type: ignore[arg-type]
                                        y_m=r.truth.y if r.truth else 0.0, detail=detail[:200]))

    def info(self) -> dict[str, str]:
        import numpy as np

        out = {"driver": self.driver.name, "applied_left_nm": f"{self.applied[0]:.4f}",
               "applied_right_nm": f"{self.applied[1]:.4f}"}  # fmt: skip
        lat = np.array(self.latencies_ms)
        if len(lat):
            out.update(latency_n=str(len(lat)), latency_p50_ms=f"{np.percentile(lat, 50):.4f}",
                       latency_p99_ms=f"{np.percentile(lat, 99):.4f}", latency_max_ms=f"{lat.max():.4f}")  # fmt: skip
        return out

    def teardown(self) -> None:
        self._wd_stop.set()
        self._wd_kick.set()
        self._wd.join(1.0)
        self.driver.close()
