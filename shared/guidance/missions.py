"""Mission builders: the one home of every :class:`shared.bus.messages.Mission` made from a start and a goal.

- :func:`route_mission` — what ``POST /robots/{id}/destination`` publishes (services/api): the route
  reference of the behavioural map (:func:`shared.bmap.route_reference.route_reference`) as a Mission.
  :func:`route_plan` is the same with the route reference kept beside the Mission (the API stores its
  GeoJSON); ``route_mission(...) == route_plan(...).mission``.
- :func:`route_only_mission` — the planned route's own geometry (:func:`shared.planning.paths.plan_path`)
  without behavioural references: the controller then steers along the route alone.
- :func:`bench_mission` — what the benches and the demo send when they bypass the API: the route mission
  on the map's shipped behavioural map (``models/bmaps/<map>.npz``), else the route-only mission; the
  reason of the fallback is returned, the caller says or records it.
- :func:`straight_mission` — a straight route with ``straight`` references in the cells it crosses (no map
  needed; the soak's endless corridor, tests).

Every builder sets ``goal_tolerance_m`` from ``controller.goal_tolerance_m`` (or the value given).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from shared.bus.messages import CellReference, Mission


def _tolerance(goal_tolerance_m: float | None) -> float:
    if goal_tolerance_m is not None:
        return float(goal_tolerance_m)
    from shared.settings import get_settings

    return float(get_settings().controller.goal_tolerance_m)


def straight_mission(x0: float, y0: float, x1: float, y1: float, *, mission_id: str, robot_id: str = "walker1",
                     goal_tolerance_m: float | None = None) -> Mission:  # fmt: skip
    """A straight route (x0, y0) → (x1, y1), sampled every ≈ 0.2 m, with a ``straight`` reference along its
    heading in every 1 m cell it crosses (grid origin (0, 0), no map hash)."""
    n = max(2, int(math.hypot(x1 - x0, y1 - y0) / 0.2))
    xs = [x0 + (x1 - x0) * i / (n - 1) for i in range(n)]
    ys = [y0 + (y1 - y0) * i / (n - 1) for i in range(n)]
    th = math.atan2(y1 - y0, x1 - x0)
    cells = {}
    for x, y in zip(xs, ys, strict=True):
        ix, iy = int(math.floor(x)), int(math.floor(y))
        cells[(ix, iy)] = CellReference(ix=ix, iy=iy, cls="straight", theta_rad=th, kappa_1pm=0.0, z=[0.0] * 5, support=1.0)
    return Mission(robot_id=robot_id, mission_id=mission_id, map_hash="", goal_x_m=x1, goal_y_m=y1, cell_m=1.0,
                   origin_x_m=0.0, origin_y_m=0.0, route_x_m=xs, route_y_m=ys, route_theta_rad=[th] * n,
                   route_kappa_1pm=[0.0] * n, cells=list(cells.values()),
                   goal_tolerance_m=_tolerance(goal_tolerance_m))  # fmt: skip


@dataclass(frozen=True)
class RoutePlan:
    """A route mission and the route reference it was made from."""

    mission: Mission
    reference: Any  # shared.bmap.route_reference.RouteReference


def route_plan(fmap: Any, bmap: Any, start: Sequence[float], goal: Sequence[float] | str, *, mission_id: str,
               robot_id: str, theta0: float | None = None, model: Any = None,
               goal_tolerance_m: float | None = None) -> RoutePlan:  # fmt: skip
    """The route reference from ``start`` (x, y) to ``goal`` (point or place name) on ``bmap`` and its Mission.

    Raises :class:`shared.bmap.route_reference.RouteError` (no route) and
    :class:`shared.bmap.artefact.BehaviouralMapError` (a behavioural map the model cannot use)."""
    from shared.bmap.route_reference import route_reference

    goal_arg: Any = goal if isinstance(goal, str) else (float(goal[0]), float(goal[1]))
    rr = route_reference(bmap, fmap, (float(start[0]), float(start[1])), goal_arg, model=model, theta0=theta0)
    mission = rr.to_mission(mission_id, robot_id).model_copy(update={"goal_tolerance_m": _tolerance(goal_tolerance_m)})
    return RoutePlan(mission, rr)


def route_mission(fmap: Any, bmap: Any, start: Sequence[float], goal: Sequence[float] | str, *, mission_id: str,
                  robot_id: str, theta0: float | None = None, model: Any = None,
                  goal_tolerance_m: float | None = None) -> Mission:  # fmt: skip
    """The Mission of the route reference from ``start`` to ``goal``: exactly what the API publishes for a
    destination (see :func:`route_plan`)."""
    return route_plan(fmap, bmap, start, goal, mission_id=mission_id, robot_id=robot_id, theta0=theta0, model=model,
                      goal_tolerance_m=goal_tolerance_m).mission  # fmt: skip


def route_only_mission(fmap: Any, start: Sequence[float], goal: Sequence[float] | str, *, mission_id: str,
                       robot_id: str = "walker1", theta0: float | None = None,
                       goal_tolerance_m: float | None = None) -> Mission:  # fmt: skip
    """The planned route from ``start`` to ``goal`` with no cell references (the map's danger zones kept).

    Raises :class:`shared.bmap.route_reference.RouteError` (unknown place) and
    :class:`shared.planning.paths.PathError` (no path)."""
    from shared.bmap.route_reference import resolve_goal
    from shared.planning.paths import plan_path

    g, _name = resolve_goal(fmap, goal if isinstance(goal, str) else (float(goal[0]), float(goal[1])))
    p = plan_path(fmap, (float(start[0]), float(start[1])), g, theta0=theta0)
    f = [float(v) for v in p.x], [float(v) for v in p.y], [float(v) for v in p.theta], [float(v) for v in p.kappa]
    minx, miny, _, _ = fmap.bounds
    return Mission(robot_id=robot_id, mission_id=mission_id, map_hash=fmap.content_hash(), goal_x_m=float(g[0]),
                   goal_y_m=float(g[1]), cell_m=1.0, origin_x_m=float(minx), origin_y_m=float(miny), route_x_m=f[0],
                   route_y_m=f[1], route_theta_rad=f[2], route_kappa_1pm=f[3], cells=[],
                   danger_zones=[[list(pt) for pt in d.ring] for d in fmap.danger_zones],
                   goal_tolerance_m=_tolerance(goal_tolerance_m))  # fmt: skip


def bench_mission(fmap: Any, start: Sequence[float], goal: Sequence[float] | str, *, mission_id: str,
                  robot_id: str = "walker1", theta0: float | None = None, bmap_path: str | Path | None = None,
                  goal_tolerance_m: float | None = None) -> tuple[Mission, str | None]:  # fmt: skip
    """``(mission, None)``: :func:`route_mission` on the behavioural map at ``bmap_path`` (default: the map's
    shipped one, :func:`shared.bmap.artefact.default_bmap_path`); ``(mission, reason)``: that failed
    (no or another map's behavioural map, no route reference, …) and the mission is :func:`route_only_mission`.
    """
    from shared.bmap.artefact import BehaviouralMap, default_bmap_path

    try:
        bmap = BehaviouralMap.load(bmap_path if bmap_path is not None else default_bmap_path(fmap.name), fmap=fmap)
        return route_mission(fmap, bmap, start, goal, mission_id=mission_id, robot_id=robot_id, theta0=theta0,
                             goal_tolerance_m=goal_tolerance_m), None  # fmt: skip
    except Exception as exc:  # noqa: BLE001 - any failure falls back to the route alone, with its reason
        reason = f"{type(exc).__name__}: {exc}"
    return route_only_mission(fmap, start, goal, mission_id=mission_id, robot_id=robot_id, theta0=theta0,
                              goal_tolerance_m=goal_tolerance_m), reason  # fmt: skip


__all__ = ["RoutePlan", "bench_mission", "route_mission", "route_only_mission", "route_plan", "straight_mission"]
