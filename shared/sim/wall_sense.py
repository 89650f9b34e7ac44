"""How a simulated person keeps the walker off the walls (step 4 of :mod:`shared.sim.people`).

Three rules, each on the arc the walker would roll (its body ``body_offset`` ahead of the rear axle, sampled over
``wall_look_m``) and the map's ``clearance(x, y)``:

1. **Steer clear** (:meth:`WallSense.steer`) — when the body would come closer than ``wall_margin_m`` to a wall
   along the intended arc, take the nearest steering angle (steps up to ±0.6 rad) whose arc stays clear, or the
   clearest one; :attr:`WallSense.avoiding` says so (nobody yields to a torque into a wall).
2. **Slow and stop** (:meth:`WallSense.limit_speed`) — while the wheels as they are (turned by the torque against
   the hands, or lagging them) point at a wall sooner than the hands' arc does, or at a wall within a quarter of
   ``wall_look_m`` whatever the hands do, slow so as to stop before it: v ≤ √(2 · accel · free run). Held still
   by a wall within ``stop_m`` of the end of their path, they have arrived (as close as they get).
3. **Back out** — held still by a wall farther from their end for ``back_after_s``, pull the walker back
   ``back_m`` at ``back_speed_mps`` (less if a wall is behind; the person turns their wheels the other way round
   meanwhile: :attr:`WallSense.backing`), then walk on.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

from shared.guidance.kinematics import central_angle, max_curvature
from shared.sim.profiles import Profile
from shared.sim.walker_model import WalkerState


@dataclass
class WallSense:
    """One person's sense of the walls around the walker they push, and what it keeps (see module docstring)."""

    profile: Profile
    clearance: Callable[[float, float], float]  # distance from (x, y) to the nearest wall (m)
    wheelbase: float
    track: float
    alpha_limit: float
    body_offset: float
    avoiding: bool = False  # steering off a wall (rule 1)
    held_s: float = 0.0  # how long a wall has held them still (rule 3)
    backing_m: float = 0.0  # left to pull the walker back (> 0: backing out of a corner)
    kappa_max: float = field(init=False)  # the tightest turn the wheels make (the walker model's kinematics)

    def __post_init__(self) -> None:
        self.kappa_max = max_curvature(self.alpha_limit, self.wheelbase, self.track)

    @property
    def backing(self) -> bool:
        return self.backing_m > 0.0

    def arc_body(self, st: WalkerState, alpha: float, n: int, back: bool = False) -> Iterator[tuple[float, float, float]]:
        """(distance rolled, body centre x, y) at ``n`` even steps over ``wall_look_m`` of the arc of wheel angle
        ``alpha`` (rolled backwards with ``back``; the distance is then negative)."""
        k = math.tan(alpha) / self.wheelbase
        for i in range(1, n + 1):
            d = self.profile.wall_look_m * i / n * (-1.0 if back else 1.0)
            th = st.theta + k * d
            if abs(k) > 1e-6:
                x = st.x + (math.sin(th) - math.sin(st.theta)) / k
                y = st.y - (math.cos(th) - math.cos(st.theta)) / k
            else:
                x, y = st.x + d * math.cos(st.theta), st.y + d * math.sin(st.theta)
            yield d, x + self.body_offset * math.cos(th), y + self.body_offset * math.sin(th)

    def wheels_angle(self, st: WalkerState) -> float:
        """The central angle of the wheels as they are — the arc the walker rolls on (the walker model's kinematics)."""
        return central_angle(st.alpha_l, st.alpha_r, self.wheelbase, self.track, self.kappa_max)

    def arc_clearance(self, st: WalkerState, alpha: float) -> float:
        return min(self.clearance(x, y) for _d, x, y in self.arc_body(st, alpha, 4))

    def free_run(self, st: WalkerState, alpha: float, back: bool = False) -> float:
        """How far the walker can roll (forwards, or backwards with ``back``) on the arc of wheel angle ``alpha``
        before its body touches a wall (within ``wall_look_m``; inf beyond)."""
        n = 8
        for d, x, y in self.arc_body(st, alpha, n, back):
            if self.clearance(x, y) < 0.02:
                return abs(d) - self.profile.wall_look_m / n
        return math.inf

    def steer(self, st: WalkerState, alpha_c: float) -> float:
        """Rule 1: the steering angle that keeps the intended arc ``wall_margin_m`` off the walls."""
        margin = self.profile.wall_margin_m
        if self.arc_clearance(st, alpha_c) >= margin:
            self.avoiding = False
            return alpha_c
        self.avoiding = True
        best, best_c = alpha_c, -math.inf
        for step in (0.1, 0.2, 0.3, 0.45, 0.6):
            for sgn in (1.0, -1.0):
                a = max(-self.alpha_limit, min(self.alpha_limit, alpha_c + sgn * step))
                c = self.arc_clearance(st, a)
                if c >= margin:
                    return a
                if c > best_c:
                    best, best_c = a, c
        return best

    def limit_speed(self, st: WalkerState, dt: float, alpha_c: float, v_des: float, v: float, end_d: float,
                    arrived: bool) -> tuple[float, bool]:  # fmt: skip
        """Rules 2 and 3 for a person walking at ``v`` who wants ``v_des`` on the arc ``alpha_c``, ``end_d`` from
        the end of their path: (the speed to aim for now — negative while backing out —, whether they have
        arrived). Stopped, they keep opposing the torque; the guidance disengages from a person who opposes it."""
        pr = self.profile
        want = v_des
        run = self.free_run(st, self.wheels_angle(st))
        if run <= pr.wall_look_m / 4 or (run < math.inf and self.free_run(st, alpha_c) > run):
            v_des = min(v_des, math.sqrt(max(0.0, 2.0 * pr.accel_mps2 * (run - 0.05))))
            if v_des == 0.0 and v == 0.0 and end_d < pr.stop_m:
                arrived = True  # held by a wall beside the end of their path: as close as they get
        return self._back_out(st, dt, want, v_des, v, arrived), arrived

    def _back_out(self, st: WalkerState, dt: float, want: float, v_des: float, v: float, arrived: bool) -> float:
        pr = self.profile
        if self.backing_m > 0.0:
            self.backing_m -= abs(v) * dt
            if self.backing_m <= 0.0 or self.free_run(st, self.wheels_angle(st), back=True) <= 0.0:
                self.backing_m = 0.0
                return 0.0
            return -pr.back_speed_mps
        if pr.back_m > 0.0 and want > 0.0 and v_des == 0.0 and v == 0.0 and not arrived:
            self.held_s += dt
            if self.held_s >= pr.back_after_s:
                self.held_s, self.backing_m = 0.0, pr.back_m
        else:
            self.held_s = 0.0
        return v_des
