"""Route reference on the shipped cross behavioural map with the shipped default model:
classes and headings along routes, neighbour inheritance, Mission / GeoJSON export, errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared.bmap.artefact import BehaviouralMap, BehaviouralMapError, model_identity
from shared.bmap.circular import angle_diff, circular_mean
from shared.bmap.grid import cell_index
from shared.bmap.route_reference import (
    MAX_ROUTE_POINTS,
    ROUTE_ERROR_KINDS,
    RouteError,
    RouteReference,
    route_reference,
)
from shared.maps.model import FloorMap
from shared.planning.sampling import PathSet, SampledPath
from tests.factories import REPO, FakeModel, sq

TOL = math.radians(20)


@pytest.fixture(scope="module")
def cross() -> tuple[BehaviouralMap, FloorMap, object]:
    from shared.behaviour.classifier import load_model
    from shared.maps.loading import load_map

    fmap = load_map("cross")
    model = load_model("default")
    bm = BehaviouralMap.load(REPO / "models" / "bmaps" / "cross.npz", fmap=fmap, model_id=model_identity(model))
    return bm, fmap, model


def _route_heading(rr: RouteReference, ix: int, iy: int) -> float:
    """Heading of the route's samples in cell (ix, iy), computed independently of the module."""
    g = (rr.origin_x, rr.origin_y, rr.cell_m)
    sel = [i for i in range(len(rr.path)) if cell_index(rr.path.x[i], rr.path.y[i], *g) == (ix, iy)]
    assert sel
    return circular_mean(rr.path.theta[sel])[0]


def _in_square(c, x0: int, x1: int, y0: int, y1: int) -> bool:
    return x0 <= c.ix < x1 and y0 <= c.iy < y1


def test_west_to_north_turns_left_at_the_intersection(cross) -> None:
    bm, fmap, model = cross
    rr = route_reference(bm, fmap, (1.0, 10.0), (10.0, 19.0), model=model)
    on = rr.route_cells
    assert (on[0].ix, on[0].iy) == (1, 10) and (on[-1].ix, on[-1].iy) == (10, 18)
    crossing = [c for c in on if _in_square(c, 8, 12, 8, 12)]
    assert crossing and all(c.cls == "left" for c in crossing), [(c.ix, c.iy, c.cls) for c in crossing]
    west_arm = [c for c in on if c.ix <= 3]
    north_arm = [c for c in on if c.iy >= 17]
    assert west_arm and all(c.cls == "straight" for c in west_arm)
    assert north_arm and all(c.cls == "straight" for c in north_arm)
    for c in on:
        assert angle_diff(c.theta, _route_heading(rr, c.ix, c.iy)) <= TOL, c
    # the references come from the behavioural map, not only from the route itself
    assert sum(c.matched for c in on) >= 0.6 * len(on)
    assert all(0 < c.support <= 1 for c in on if c.matched)
    assert all(c.support == 0 for c in on if not c.matched)
    assert all(len(c.z) == model.latent for c in on)


def test_east_to_west_is_straight_all_along(cross) -> None:
    bm, fmap, model = cross
    rr = route_reference(bm, fmap, (19.0, 10.0), "west", model=model)
    assert rr.goal == (1.0, 10.0) and rr.goal_name == "west"
    on = rr.route_cells
    assert len(on) >= 17
    assert all(c.cls == "straight" for c in on), [(c.ix, c.iy, c.cls) for c in on]
    assert all(angle_diff(c.theta, math.pi) <= TOL for c in on)
    assert sum(c.matched for c in on) >= 0.6 * len(on)


def test_near_route_cells_inherit_the_nearest_route_reference(cross) -> None:
    bm, fmap, model = cross
    rr = route_reference(bm, fmap, (19.0, 10.0), (1.0, 10.0), model=model)
    on = {(c.ix, c.iy): c for c in rr.route_cells}
    near = [c for c in rr.cells if c.distance_cells > 0]
    assert near and len({(c.ix, c.iy) for c in rr.cells}) == len(rr.cells)
    for c in near:
        assert 1 <= c.distance_cells <= 2
        assert bm.grid.valid[int(bm.grid.flat(c.ix, c.iy))]
        d = {k: math.hypot(k[0] - c.ix, k[1] - c.iy) for k in on}
        src = on[min(d, key=d.get)]
        assert (c.cls, c.theta, c.support) == (src.cls, src.theta, src.support)
    # the whole corridor width (4 cells) is covered: a person drifting sideways keeps a reference
    for ix in range(1, 19):
        for iy in range(8, 12):
            assert rr.reference_at(ix + 0.5, iy + 0.5) is not None
    assert rr.reference_at(3.5, 3.5) is None  # inside a block, far from the route


def test_accepted_modes_are_the_goal_directed_modes_of_each_cell(cross) -> None:
    from shared.behaviour.windows import CLASSES
    from shared.settings import get_settings

    bm, fmap, model = cross
    cfg = get_settings().bmap
    rr = route_reference(bm, fmap, (1.0, 10.0), (10.0, 19.0), model=model)
    m, off = bm.modes, bm._offsets
    for c in rr.cells:
        acc = c.modes
        assert len(acc) <= 16 and all(k in CLASSES for k, _ in acc)
        if c.distance_cells == 0:
            assert acc[0] == (c.cls, pytest.approx(c.route_theta))  # the route's own behaviour comes first
        flat = int(bm.grid.flat(np.array([c.ix]), np.array([c.iy]))[0])
        modes = {(CLASSES[int(m["mode_class"][i])], round(float(m["mode_theta"][i]), 9), float(m["mode_prior"][i]))
                 for i in range(int(off[flat]), int(off[flat + 1]))}  # fmt: skip
        for k, t in acc[1 if c.distance_cells == 0 else 0:]:
            prior = [p for kk, tt, p in modes if kk == k and tt == round(t, 9)]
            assert prior and prior[0] >= cfg.accept_min_prior  # a real mode of this very cell
    # at the intersection people heading north are accepted; straight on towards the east arm is not
    mid = [c for c in rr.cells if (c.ix, c.iy) == (10, 10)][0]
    assert mid.modes and not any(k == "straight" and angle_diff(t, 0.0) < 0.3 for k, t in mid.modes)
    # the west arm accepts walking east
    west = [c for c in rr.route_cells if c.ix <= 3]
    assert all(any(angle_diff(t, 0.0) <= TOL for _, t in c.modes) for c in west)
    # the mission carries them
    mis = rr.to_mission("m")
    by = {(c.ix, c.iy): c for c in mis.cells}
    for c in rr.cells:
        assert [(a.cls, a.theta_rad) for a in by[(c.ix, c.iy)].accepted] == [(k, pytest.approx(t)) for k, t in c.modes]


def test_mission_and_geojson(cross) -> None:
    from shared.bus.messages import Mission, decode, encode

    bm, fmap, model = cross
    rr = route_reference(bm, fmap, (10.0, 1.0), "east", model=model)
    m = rr.to_mission("mission-1", robot_id="walker2")
    assert isinstance(m, Mission) and m.robot_id == "walker2" and m.mission_id == "mission-1"
    assert m.map_hash == fmap.content_hash() and m.bmap_id == bm.bmap_id
    assert (m.origin_x_m, m.origin_y_m, m.cell_m) == (0.0, 0.0, 1.0)
    assert (m.goal_x_m, m.goal_y_m) == (19.0, 10.0)
    assert len(m.route_x_m) == len(rr.path) <= MAX_ROUTE_POINTS
    assert len(m.route_theta_rad) == len(m.route_kappa_1pm) == len(m.route_x_m)
    assert len(m.cells) == len(rr.cells)
    assert decode(encode(m), Mission) == m
    # the controller's cheap lookup finds a reference for every route point
    refs = {(c.ix, c.iy): c for c in m.cells}
    for x, y in zip(m.route_x_m, m.route_y_m, strict=False):
        assert cell_index(x, y, m.origin_x_m, m.origin_y_m, m.cell_m) in refs
    gj = rr.to_geojson()
    assert gj["type"] == "Feature" and gj["geometry"]["type"] == "LineString"
    assert gj["geometry"]["coordinates"][0] == [10.0, 1.0]
    assert gj["properties"]["goal_name"] == "east" and len(gj["properties"]["cells"]) == len(rr.cells)


def test_mission_carries_danger_zones_and_subsamples_long_routes() -> None:
    from shared.maps.loading import load_map

    fmap = load_map("povo2Atrium")
    assert fmap.danger_zones
    bm = BehaviouralMap.load(REPO / "models" / "bmaps" / "povo2Atrium.npz", fmap=fmap)
    rr = route_reference(bm, fmap, (-4.3, 1.1), "east_bay")
    m = rr.to_mission("m2")
    assert m.danger_zones == [[[x, y] for x, y in d.ring] for d in fmap.danger_zones]
    # a long route is subsampled to at most MAX_ROUTE_POINTS, keeping both ends
    s = np.arange(0, 500.0, 0.1)
    long = SampledPath(s, s % 10, np.zeros_like(s), np.zeros_like(s), np.zeros_like(s))
    rr.path = long
    m = rr.to_mission("m3")
    assert len(m.route_x_m) <= MAX_ROUTE_POINTS and m.route_x_m[-1] == pytest.approx(long.x[-1])


@pytest.mark.parametrize(
    "goal, kind",
    [((4.0, 4.0), "in_wall"), ((40.0, 4.0), "outside"), ((10.0, -3.0), "outside"), ("kitchen", "unknown_place")],
)
def test_bad_destinations(cross, goal, kind: str) -> None:
    bm, fmap, model = cross
    with pytest.raises(RouteError) as e:
        route_reference(bm, fmap, (1.0, 10.0), goal, model=model)
    assert e.value.kind == kind and kind in ROUTE_ERROR_KINDS
    assert isinstance(e.value, ValueError)
    assert "cross" in str(e.value)
    if kind == "unknown_place":
        assert "north" in str(e.value)  # lists the known places


def test_bad_start(cross) -> None:
    bm, fmap, model = cross
    with pytest.raises(RouteError) as e:
        route_reference(bm, fmap, (15.0, 15.0), "north", model=model)
    assert e.value.kind == "in_wall" and "start" in str(e.value)


def test_unreachable_destination() -> None:
    # two rooms separated by a full-height wall
    fmap = FloorMap("two_rooms", sq(0, 0, 10, 4), (sq(4.9, 0, 5.1, 4),))
    bm = build_behavioural_map_empty(fmap)
    with pytest.raises(RouteError) as e:
        route_reference(bm, fmap, (1.0, 2.0), (9.0, 2.0), model=FakeModel())
    assert e.value.kind == "unreachable" and "no walkable route" in str(e.value)
    ok = route_reference(bm, fmap, (1.0, 2.0), (4.0, 2.0), model=FakeModel())
    assert all(not c.matched for c in ok.route_cells)  # no modes: the route's own values


def build_behavioural_map_empty(fmap: FloorMap) -> BehaviouralMap:
    from shared.bmap.build import build_behavioural_map

    return build_behavioural_map(fmap, FakeModel(), paths=PathSet([], np.zeros(0)))


def test_model_mismatch_is_refused(cross) -> None:
    bm, fmap, _ = cross
    with pytest.raises(BehaviouralMapError, match="not the one"):
        route_reference(bm, fmap, (1.0, 10.0), "north", model=FakeModel())


def test_default_model_is_loaded_from_the_bmap(cross) -> None:
    bm, fmap, model = cross
    a = route_reference(bm, fmap, (1.0, 10.0), "north")
    b = route_reference(bm, fmap, (1.0, 10.0), "north", model=model)
    assert [(c.ix, c.iy, c.cls) for c in a.cells] == [(c.ix, c.iy, c.cls) for c in b.cells]
    assert a.path.length == pytest.approx(b.path.length)


def test_route_error_kind_is_checked() -> None:
    with pytest.raises(ValueError):
        RouteError("nope", "x")
