"""Simulated people pushing the walker: the person model (profiles: :mod:`shared.sim.profiles`; intended paths:
:mod:`shared.sim.intent`).

A person walks towards their *own* goal along their *own* intended path and steers the
walker by the effort they put on the front wheels through the handles; they also set the
forward speed. Per control step (:meth:`Person.act`):

1. **Intent** — pure pursuit on the intended path: the look-ahead point ``lookahead_m``
   ahead of the nearest path point gives the curvature κ = 2 sin η / ℓ (η = bearing of the
   point from the walker's heading), the central steering angle α_c = atan(L κ) (+ the
   profile's heading noise, an Ornstein–Uhlenbeck process, and constant drift), and the
   Ackermann wheel angles α*_l, α*_r.
2. **Effort** — a PD "hand" on each wheel: τ_p = k_p (α* − α) − k_d α̇, saturated to
   ``max_effort_nm``.
3. **Yielding** — the person feels the motor torque τ_m at the handles. Where it opposes
   their effort, with s = min(1, |τ_m| / feel_nm): a yielding person relaxes,
   τ_p ← (1 − yielding · s) τ_p (yielding = 1 lets the wheels be steered entirely); a forcing
   person pushes harder, τ_p ← (1 + forcing · s) τ_p. Nobody yields into a wall: while
   keeping the walker off one (see 4.) the person pushes against the torque, τ_p ← (1 + max(forcing, 1) · s) τ_p. A
   yielding person whose intent is a
   wrong exit is also *persuaded*: the felt opposition accumulates
   (c += yielding · s · dt / convince_s) and at c ≥ 1 they give up their wrong goal and walk
   to the mission goal (their own new path, planned from where they are).
4. **Walls** (:mod:`shared.sim.wall_sense`) — people keep the walker off the walls: when the walker's footprint would come
   closer than ``wall_margin_m`` to a wall within ``wall_look_m`` along the intended arc, the
   person picks the nearest steering angle (in steps up to ±0.6 rad) whose arc stays clear,
   or the clearest one; and while the wheels (turned by the torque against their hands, or lagging them) point
   at a wall sooner than the hands' arc does, or at a wall within a quarter of ``wall_look_m`` whatever the hands
   do, they slow down so as to stop before it (v ≤ √(2 · accel · free run on the wheels' arc)). Held still by a
   wall within ``stop_m`` of the end of their path, they have arrived (as close as they get); held still farther
   away for ``back_after_s``, they pull the walker back ``back_m`` at ``back_speed_mps`` with the wheels the other
   way round (the front swings towards where they want to go), less if a wall is behind, then walk on.
5. **Speed** — ``speed_mps`` slowed in curves (v / (1 + 0.5 |κ|)), ramped with
   ``accel_mps2``, and down to zero over the last ``stop_m`` of their path (arrival; the ramp
   follows the straight distance to the path's end, so a walker beside it still gets there).
6. **Other people** (:meth:`Person.react_to_pedestrians`, when the world has any) — people see
   the others walk and make room as people do, for each one ahead within ``look_m``. Someone
   walking across the walker's way is let pass: the person brakes to stop before the stretch of
   their own path ahead within ``comfort_m`` of the other's line while the other is in it (unless
   they are through it before the other comes; already well inside it, they walk on through only if that
   is done before the other comes — at half their speed at least — else they stop and pull back, below). For the
   others, when the predicted closest approach (both at constant velocity, within ``horizon_s``)
   leaves less than ``comfort_m`` between the walker's footprint and them, the person slows (to a
   stop when the approach is less than ``stop_s`` away, full speed again when it is
   ``stop_s + tau_s`` away or more; at half speed at least for someone coming the other way). Anyone
   already that close in front slows them in proportion to the gap left; and they step aside,
   away from the side where the other will pass (up to ``max_aside_rad`` of steering) — before
   the walls are considered (4.), so nobody steps aside into a wall. Standing still (stopped for
   someone, or caught at the edge of their way) while someone still coming would pass the footprint
   closer than ``comfort_m`` (they at constant velocity, within ``horizon_s``), the person pulls the
   walker back at (0.25 + the room missing ÷ ``comfort_m``) × ``back_speed_mps``, all of it at most,
   ``back_m`` at most per encounter and never into a wall behind (:class:`Reaction`).

Profiles are data: ``shared/data/people.json``, then ``settings.sim.profiles_file``, then
``settings.sim.profiles`` (name → parameters, merged over a same-named profile). The five
bundled ones: ``diligent`` (the planned route), ``alternative`` (another human-like path to
the same goal: a different roadmap seed and clearance), ``rough`` (the route with heading
noise and drift), ``deviating`` (a wrong exit at the intersection, yielding), ``forcing``
(a wrong exit, opposing every correction); ``reckless`` (forcing, towards a place of its own
beyond a danger zone: the Povo 2 atrium's north passage up the stairs).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from shared.common.angles import wrap
from shared.guidance.kinematics import ackermann_angles
from shared.sim.intent import IntentPath
from shared.sim.profiles import Profile
from shared.sim.walker_model import WalkerState
from shared.sim.wall_sense import WallSense


# ---------------------------------------------------------------------- the person model
@dataclass(frozen=True)
class Reaction:
    """How a person makes room for other people (step 6 of the module docstring)."""

    look_m: float = 5.0
    horizon_s: float = 4.0
    comfort_m: float = 0.6
    stop_s: float = 0.8
    tau_s: float = 2.0
    max_aside_rad: float = 0.35
    body_radius_m: float = 0.33


def _approach(rx: float, ry: float, vx: float, vy: float, horizon_s: float) -> tuple[float, float, float]:
    """Closest approach of someone at (rx, ry) moving at (vx, vy), both relative to the walker: (the time to it within
    [0, ``horizon_s``], where they are then, x and y)."""
    v2 = vx * vx + vy * vy
    t = 0.0 if v2 < 1e-9 else max(0.0, min(horizon_s, -(rx * vx + ry * vy) / v2))
    return t, rx + vx * t, ry + vy * t


@dataclass
class PersonAct:
    v: float
    effort_l: float
    effort_r: float
    alpha_ref_l: float
    alpha_ref_r: float
    felt: float  # s ∈ [0, 1]
    opposing: bool


class Person:
    def __init__(
        self,
        profile: Profile,
        path: Any,
        goal: tuple[float, float],
        *,
        wheelbase: float = 0.6,
        track: float = 0.5,
        alpha_limit: float = 1.2,
        seed: int = 0,
        replan: Callable[[float, float, float], Any] | None = None,
        rejoin: Callable[[float, float, float, tuple[float, float]], Any] | None = None,
        true_goal: tuple[float, float] | None = None,
        clearance: Callable[[float, float], float] | None = None,
        body_offset: float = 0.3,
    ) -> None:
        self.profile = profile
        self.path = IntentPath.of(path)
        self.goal = goal
        self.true_goal = true_goal if true_goal is not None else goal
        self.L, self.T, self.alpha_limit = wheelbase, track, alpha_limit
        self.rng = np.random.default_rng(seed)
        self.replan = replan
        self.rejoin = rejoin
        self.own = self.path  # intent "track": the recorded path they come back to
        self.rejoining = False
        self.body_offset = body_offset
        self.walls = (None if clearance is None else
                      WallSense(profile, clearance, wheelbase, track, alpha_limit, body_offset))
        self.i = 0
        self.v = 0.0
        self.noise = 0.0
        self.conviction = 0.0
        self.convinced = False
        self.arrived = False
        self.pedestrians: Callable[[], Any] | None = None  # the world's other people now (PedState-like), if any
        self.reaction = Reaction()
        self.yielding_to: str | None = None  # the id of the person being made room for, if any
        self.stepped_back_m = 0.0  # how far they have pulled the walker back for the people around (≤ back_m)

    @property
    def remaining_m(self) -> float:
        return float(self.path.length - self.path.s[self.i])

    def _nearest(self, x: float, y: float) -> int:
        p = self.path
        lo, hi = max(0, self.i - 5), min(len(p.x), self.i + 40)
        d = np.hypot(p.x[lo:hi] - x, p.y[lo:hi] - y)
        j = lo + int(np.argmin(d))
        if d[j - lo] > 2.0:  # pushed far off: search the rest of the path ahead
            dd = np.hypot(p.x[self.i:] - x, p.y[self.i:] - y)
            j = self.i + int(np.argmin(dd))
        return max(self.i, j)

    def _switch_to_true_goal(self, st: WalkerState) -> None:
        self.convinced = True
        if self.replan is None:
            return
        try:
            path = self.replan(st.x, st.y, st.theta)
        except Exception:  # noqa: BLE001 - no path from here: keep walking the old one
            return
        self.path, self.goal, self.i = IntentPath.of(path), self.true_goal, 0

    def _rejoin_own_path(self, st: WalkerState) -> None:
        """Intent ``track``: pushed more than ``rejoin_m`` off their own path, the person plans a way back to it (to the
        point of it ``lookahead_m`` past the nearest one) and walks that, then the rest of their own path."""
        own = self.own
        d = np.hypot(own.x - st.x, own.y - st.y)
        j = int(np.argmin(d))
        if d[j] <= self.profile.rejoin_m or self.rejoin is None:
            return
        k = min(len(own.s) - 1, int(np.searchsorted(own.s, own.s[j] + self.profile.lookahead_m)))
        try:
            back = self.rejoin(st.x, st.y, st.theta, (float(own.x[k]), float(own.y[k])))
        except Exception:  # noqa: BLE001 - no way back planned: keep pursuing the own path
            return
        x = np.concatenate([np.asarray(back.x, float), own.x[k + 1:]])
        y = np.concatenate([np.asarray(back.y, float), own.y[k + 1:]])
        self.path = IntentPath(x, y, np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))]))
        self.own, self.i, self.rejoining = self.path, 0, True

    def act(self, dt: float, st: WalkerState, torque_l: float = 0.0, torque_r: float = 0.0) -> PersonAct:
        pr = self.profile
        if pr.intent == "track":
            self._rejoin_own_path(st)
        p = self.path
        self.i = self._nearest(st.x, st.y)
        # ---- pure pursuit
        s_t = p.s[self.i] + pr.lookahead_m
        j = min(int(np.searchsorted(p.s, s_t)), len(p.s) - 1)
        tx, ty = p.x[j], p.y[j]
        ld = max(math.hypot(tx - st.x, ty - st.y), 0.3)
        eta = wrap(math.atan2(ty - st.y, tx - st.x) - st.theta)
        kappa = 2.0 * math.sin(eta) / ld
        if pr.heading_noise_rad > 0:  # Ornstein–Uhlenbeck heading noise
            a = dt / pr.noise_tau_s
            self.noise += -a * self.noise + pr.heading_noise_rad * math.sqrt(2 * a) * float(self.rng.normal())
        alpha_c = math.atan(self.L * kappa) + self.noise + pr.drift_rad
        alpha_c = max(-self.alpha_limit, min(self.alpha_limit, alpha_c))
        alpha_c, slow = self.react_to_pedestrians(st, alpha_c)
        slow = self._step_back(st, dt, slow)
        walls = self.walls
        if walls is not None:
            alpha_c = walls.steer(st, alpha_c)
        backing = walls is not None and walls.backing
        if backing:  # pulled back with the wheels the other way round, the front swings towards where they want to go
            alpha_c = -alpha_c
        k_c = math.tan(alpha_c) / self.L
        vref = max(self.v, 0.1)
        a_l, a_r = ackermann_angles(vref * k_c, vref, self.L, self.T)
        # ---- effort (PD hand) and the reaction to the felt torque
        el = pr.kp_nm_per_rad * (a_l - st.alpha_l) - pr.kd_nms_per_rad * st.rate_l
        er = pr.kp_nm_per_rad * (a_r - st.alpha_r) - pr.kd_nms_per_rad * st.rate_r
        felt = min(1.0, max(abs(torque_l), abs(torque_r)) / pr.feel_nm)
        opposing = False
        out = []
        for e, t in ((el, torque_l), (er, torque_r)):
            if e * t < 0:
                opposing = True
                if walls is not None and walls.avoiding:  # keeping off a wall: nobody yields into it
                    e *= 1.0 + max(pr.forcing, 1.0) * felt
                else:
                    e *= (1.0 - pr.yielding * felt) * (1.0 + pr.forcing * felt)
            out.append(max(-pr.max_effort_nm, min(pr.max_effort_nm, e)))
        if opposing and pr.intent == "wrong_exit" and not self.convinced and pr.yielding > 0:
            self.conviction += pr.yielding * felt * dt / pr.convince_s
            if self.conviction >= 1.0:
                self._switch_to_true_goal(st)
        # ---- speed
        rem = self.remaining_m
        end_d = math.hypot(p.x[-1] - st.x, p.y[-1] - st.y)
        v_des = slow * (pr.back_speed_mps if slow < 0 else pr.speed_mps / (1.0 + 0.5 * abs(k_c)))
        if rem < pr.stop_m or (j == len(p.s) - 1 and end_d < pr.stop_m):
            # the straight-line distance: a walker that ended up beside the end of its path still walks there
            v_des *= max(0.0, min(end_d, pr.stop_m) - 0.15) / pr.stop_m
        if end_d < 0.25 or (rem < 0.2 and end_d < 0.3):
            self.arrived = True
        if self.arrived:
            v_des = 0.0
        if walls is not None:  # slow before a wall, stop, back out of a corner
            v_des, self.arrived = walls.limit_speed(st, dt, alpha_c, v_des, self.v, end_d, self.arrived)
        dv = max(-pr.accel_mps2 * 2 * dt, min(pr.accel_mps2 * dt, v_des - self.v))
        backing = walls is not None and walls.backing
        self.v = max(-pr.back_speed_mps if (backing or self.v < 0.0 or v_des < 0.0) else 0.0, self.v + dv)
        return PersonAct(self.v, out[0], out[1], a_l, a_r, felt, opposing)

    def _step_back(self, st: WalkerState, dt: float, slow: float) -> float:
        """Step 6's pull back: ``slow`` (< 0: back at that share of ``back_speed_mps``) within ``back_m`` per
        encounter and the free run behind the walker; 0 (stand) once either is used up."""
        if slow >= 0.0:
            if slow > 0.0:
                self.stepped_back_m = 0.0  # walking on: the next encounter has its own
            return slow
        self.stepped_back_m += max(0.0, -self.v) * dt
        room = self.profile.back_m - self.stepped_back_m
        if self.walls is not None:
            room = min(room, self.walls.free_run(st, self.walls.wheels_angle(st), back=True) - 0.05)
        return slow if room > 0.0 else 0.0

    def react_to_pedestrians(self, st: WalkerState, alpha_c: float) -> tuple[float, float]:
        """Step 6: (the steering angle stepped aside, the speed factor in [−1, 1]: < 0 pulls the walker back) for
        the people around."""
        self.yielding_to = None
        if self.pedestrians is None:
            return alpha_c, 1.0
        people = self.pedestrians()
        if not people:
            return alpha_c, 1.0
        r = self.reaction
        c, s = math.cos(st.theta), math.sin(st.theta)
        bx, by = st.x + self.body_offset * c, st.y + self.body_offset * s
        v = max(self.v, 0.3)
        factor, aside, worst, back = 1.0, 0.0, math.inf, 0.0
        standing = abs(self.v) < 0.05 or self.v < 0.0
        for q in people:
            rx, ry = q.x - bx, q.y - by
            if math.hypot(rx, ry) > r.look_m or rx * c + ry * s < -0.3:  # far, or behind the walker
                continue
            wx, wy = q.vx - v * c, q.vy - v * s  # their velocity relative to the walker
            tca, mx, my = _approach(rx, ry, wx, wy, r.horizon_s)
            miss = math.hypot(mx, my) - q.radius - r.body_radius_m
            gap = math.hypot(rx, ry) - q.radius - r.body_radius_m
            f = self._yield_to_crossing(q, rx, ry, c, s)
            if f is None:  # not crossing the walker's way: the closest approach decides
                if miss >= r.comfort_m and gap >= r.comfort_m:
                    continue
                f = min(1.0, max(0.0, (tca - r.stop_s) / r.tau_s)) if miss < r.comfort_m else 1.0
                if (q.vx * c + q.vy * s) < -0.5 * math.hypot(q.vx, q.vy):  # coming the other way: make room, keep going
                    f = max(f, 0.5)
            if gap < r.comfort_m and rx * c + ry * s > 0:  # already this close, in front: in proportion to the gap
                f = min(f, max(0.0, gap / r.comfort_m))
            if miss < r.comfort_m:
                urgency = min(1.0, max(0.0, 1.0 - miss / r.comfort_m))
                lat = -s * mx + c * my  # where they pass: left (> 0) or right of the walker
                aside += -math.copysign(r.max_aside_rad * urgency, lat if abs(lat) > 1e-6 else 1.0)
            if standing and f == 0.0:  # standing for them: do they pass the walker as it stands far enough off?
                if q.vx * q.vx + q.vy * q.vy >= 0.04:
                    t0, px, py = _approach(rx, ry, q.vx, q.vy, r.horizon_s)
                    left = math.hypot(px, py) - q.radius - r.body_radius_m
                    if t0 > 0.0 and left < r.comfort_m:
                        back = max(back, min(1.0, (r.comfort_m - left) / r.comfort_m + 0.25))
            if f < factor or miss < worst:
                self.yielding_to = q.id
            factor, worst = min(factor, f), min(worst, miss)
        aside = max(-r.max_aside_rad, min(r.max_aside_rad, aside))
        return max(-self.alpha_limit, min(self.alpha_limit, alpha_c + aside)), (-back if back > 0.0 else factor)

    def _yield_to_crossing(self, q: Any, rx: float, ry: float, c: float, s: float) -> float | None:
        """Someone walking across the walker's way (more than 30° to its heading): the speed factor that lets them
        pass. The person knows their own way ahead (the next ``look_m`` of their path, the footprint
        ``body_offset`` ahead of the rear axle): they stop (braking at ``accel_mps2``) before the stretch of it
        within ``comfort_m`` of the other's line while the other is in it — full speed when they are out of that
        stretch before the other comes or when the other has passed. Already well inside it (0.3 m or more), they
        walk on through when that is done, at half their speed at least, before the other comes (or the other is
        more than ``horizon_s`` away), else they stop (0: and pull back, :meth:`react_to_pedestrians`). None: not
        crossing, or their line does not come near the way."""
        r = self.reaction
        sq = math.hypot(q.vx, q.vy)
        if sq < 0.2 or abs(c * q.vy - s * q.vx) / sq < 0.5:
            return None
        p = self.path
        ux, uy = q.vx / sq, q.vy / sq
        a = np.arange(0.0, r.look_m, 0.1)
        sk = np.clip(p.s[self.i] + a + self.body_offset, 0.0, p.length)
        px, py = np.interp(sk, p.s, p.x), np.interp(sk, p.s, p.y)
        # the way ahead from where the footprint is now (the path moved by the walker's offset from it), relative
        # to the other's position now, which is (rx, ry) from the footprint
        ox, oy = px - px[0] - rx, py - py[0] - ry
        lam = ox * ux + oy * uy  # along their line
        delta = np.abs(ox * uy - oy * ux)  # from their line
        clear = q.radius + r.body_radius_m + r.comfort_m
        zone = np.flatnonzero(delta < clear)
        if len(zone) == 0:
            return None
        t_in = (float(lam[zone].min()) - clear) / sq
        t_out = (float(lam[zone].max()) + clear) / sq
        d_in, d_out = float(a[zone[0]]), float(a[zone[-1]])
        if t_out <= 0.0:  # they have passed
            return 1.0
        if delta[0] < clear - 0.3:  # well in their way already: on through it if that is done before they come
            v_on = max(self.v, 0.5 * self.profile.speed_mps)
            return 1.0 if d_out / v_on < t_in - 0.5 or t_in > r.horizon_s else 0.0
        if d_out / max(self.v, 0.05) < t_in - 0.5:  # through it before they come
            return 1.0
        # stop 0.2 m short of it (a walker stopped at its edge is not in it)
        return min(1.0, math.sqrt(2.0 * self.profile.accel_mps2 * max(0.0, d_in - 0.2)) / self.profile.speed_mps)
