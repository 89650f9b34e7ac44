"""The guidance state machine without a bus: modes, disengagement, danger zones, goal blend, degraded, laws."""

from __future__ import annotations

import math

import pytest

from shared.bus.messages import Confidence, DynamicObstacle, Pose, WheelState
from shared.guidance.control_law import ErrorDifferentiator, Gains, behavioural_torque
from shared.guidance.guidance import Guidance, GuidanceInputs, MissionRejected
from shared.settings import Settings
from tests.factories import corridor_map, corridor_mission, corridor_mission_on

DT = 0.02


def settings(**controller: object) -> Settings:
    s = Settings()
    for k, v in controller.items():
        setattr(s.controller, k, v)
    return s


def conf(p_straight: float, x: float = 3.0) -> Confidence:
    rest = (1 - p_straight) / 2
    return Confidence(seq=0, p_left=rest, p_right=1 - p_straight - rest, p_straight=p_straight, latent=[0.0] * 5,
                      x_m=x, y_m=2.5)  # fmt: skip


def inputs(t: float, *, x: float = 3.0, theta: float = 0.0, effort: float | None = 0.0, p_straight: float | None = 0.95,
           alpha: float = 0.0, conf_t: float | None = None, y: float = 2.5) -> GuidanceInputs:  # fmt: skip
    c = None if p_straight is None else conf(p_straight, x)
    return GuidanceInputs(pose=Pose(seq=0, x_m=x, y_m=y, theta_rad=theta, v_mps=0.6), pose_t=t,
                          wheels=WheelState(seq=0, alpha_left_rad=alpha, alpha_right_rad=alpha, effort_left_nm=effort,
                                            effort_right_nm=effort), wheels_t=t,
                          confidence=c, confidence_t=t if conf_t is None else conf_t)  # fmt: skip


def run(g: Guidance, seconds: float, t0: float = 0.0, **kw: object) -> list:
    out, t = [], t0
    while t < t0 + seconds - 1e-9:
        out.append(g.step(inputs(t, **kw), t))  # type: ignore[arg-type]
        t += DT
    return out


def test_idle_without_a_mission_and_after_cancel() -> None:
    g = Guidance(settings())
    assert g.step(inputs(0.0), 0.0).mode == "idle"
    g.set_mission(corridor_mission(), 0.0)
    assert g.step(inputs(0.02), 0.02).mode == "guiding"
    assert not g.cancel("other") and g.cancel("m1")
    out = g.step(inputs(0.04), 0.04)
    assert out.mode == "idle" and (out.torque_left, out.torque_right) == (0.0, 0.0)


def test_confident_person_on_the_route_gets_no_torque_an_unlike_one_does() -> None:
    g = Guidance(settings())
    g.set_mission(corridor_mission(), 0.0)
    calm = run(g, 0.5, theta=0.3, p_straight=0.999)  # walks straight, as people do here: λ ≈ 0
    assert calm[-1].mode == "guiding" and calm[-1].lam < 0.01 and abs(calm[-1].torque_left) < 0.2
    g2 = Guidance(settings())
    g2.set_mission(corridor_mission(), 0.0)
    odd = run(g2, 0.5, theta=0.3, p_straight=0.05)  # classified as a turn where people walk straight
    assert odd[-1].lam > 0.9 and odd[-1].torque_left < -1.0 and odd[-1].torque_right < -1.0  # steers back right


def test_goal_reached_is_idle_and_stays_so() -> None:
    g = Guidance(settings())
    g.set_mission(corridor_mission(), 0.0)
    out = g.step(inputs(0.0, x=19.8), 0.0)
    assert out.mode == "idle" and out.diag["reason"] == "goal reached"
    assert g.step(inputs(0.02, x=10.0), 0.02).diag["reason"] == "goal reached"


def test_strong_opposition_disengages_for_disengage_s_then_guides_again() -> None:
    s = settings(opposition_time_s=0.3, disengage_s=1.0)
    g = Guidance(s)
    g.set_mission(corridor_mission(), 0.0)
    first = run(g, 0.2, theta=0.4, p_straight=0.0)  # torque < 0 (steer right)
    assert first[-1].torque_left < -s.controller.opposition_effort_nm / 10
    opposed = run(g, 0.6, t0=0.2, theta=0.4, p_straight=0.0, effort=5.0)  # the person pushes left hard
    modes = [o.mode for o in opposed]
    assert "disengaged" in modes and g.state.disengagements == 1
    assert sum("disengaged" in o.events for o in opposed) == 1
    assert all(o.torque_left == 0.0 for o in opposed[modes.index("disengaged"):])
    later = run(g, 0.4, t0=1.7, theta=0.4, p_straight=0.0)  # disengaged_until = ~0.5 + 1.0
    assert later[-1].mode == "guiding" and later[-1].torque_left < -1.0


def test_never_disengages_inside_a_danger_zone() -> None:
    zone = [[0.0, 0.0], [10.0, 0.0], [10.0, 5.0], [0.0, 5.0]]
    g = Guidance(settings(opposition_time_s=0.3))
    g.set_mission(corridor_mission(danger=[zone]), 0.0)
    out = run(g, 1.5, theta=0.4, p_straight=0.0, effort=6.0)
    assert all(o.mode == "guiding" and o.diag["in_danger_zone"] for o in out)
    assert out[-1].torque_left < -1.0 and g.state.disengagements == 0


def test_no_fresh_confidence_is_degraded_zero_or_max_lambda() -> None:
    g = Guidance(settings(confidence_timeout_s=0.5))
    g.set_mission(corridor_mission(), 0.0)
    assert g.step(inputs(0.0, p_straight=None), 0.0).mode == "degraded"
    out = g.step(inputs(1.0, theta=0.4, conf_t=0.2), 1.0)  # confidence 0.8 s old: never a stale λ
    assert out.mode == "degraded" and out.torque_left == 0.0 and out.diag["reason"] == "no fresh confidence"
    g2 = Guidance(settings(confidence_timeout_s=0.5, safe_behaviour="max_lambda"))
    g2.set_mission(corridor_mission(), 0.0)
    out2 = run(g2, 0.2, theta=0.4, p_straight=None)[-1]
    assert out2.mode == "degraded" and out2.lam == 1.0 and out2.torque_left < -1.0


def test_stale_pose_or_wheels_is_degraded_zero() -> None:
    g = Guidance(settings(pose_timeout_s=0.2))
    g.set_mission(corridor_mission(), 0.0)
    inp = inputs(0.0, theta=0.4, p_straight=0.0)
    out = g.step(inp, 0.5)
    assert out.mode == "degraded" and out.torque_left == 0.0 and "pose" in out.diag["reason"]
    assert g.step(GuidanceInputs(), 0.0).mode == "degraded"


def test_goal_change_blends_from_the_last_torque() -> None:
    s = settings(goal_blend_s=1.0)
    g = Guidance(s)
    g.set_mission(corridor_mission("a"), 0.0)
    before = run(g, 0.4, theta=-0.4, p_straight=0.0)[-1]  # steering left (torque > 0)
    assert before.torque_left > 1.0
    b = corridor_mission("b")
    assert g.set_mission(b, 0.4)
    assert not g.set_mission(b, 0.4)  # a re-send keeps the state
    after = run(g, 1.2, t0=0.4, theta=0.4, p_straight=0.0)  # now the law says steer right (torque < 0)
    steps = [abs(b.torque_left - a.torque_left) for a, b in zip([before, *after], after, strict=False)]
    assert max(steps) < 0.5 * abs(before.torque_left)  # no jump
    assert after[-1].torque_left < -1.0  # blend done


def test_a_mission_without_route_is_rejected() -> None:
    m = corridor_mission().model_copy(update={"route_x_m": [0.0], "route_y_m": [2.5], "route_theta_rad": [],
                                              "route_kappa_1pm": []})  # fmt: skip
    with pytest.raises(MissionRejected):
        Guidance(settings()).set_mission(m, 0.0)


def test_baseline_and_fixed_lambda_need_no_confidence() -> None:
    for law in ("baseline", "fixed-lambda"):
        g = Guidance(settings(), law=law)
        g.set_mission(corridor_mission(), 0.0)
        out = run(g, 0.3, theta=0.4, p_straight=None)[-1]
        assert out.mode == "guiding" and out.lam == 1.0 and out.torque_left < -1.0, law


def test_unguided_never_steers_even_far_off_the_route() -> None:
    g = Guidance(settings(), law="unguided")
    g.set_mission(corridor_mission(), 0.0)
    out = run(g, 0.5, theta=1.2, p_straight=0.01, y=2.0)  # heading off and classified unlike people: others push
    assert all((o.mode, o.torque_left, o.torque_right) == ("idle", 0.0, 0.0) for o in out)
    assert out[-1].diag["reason"].startswith("guidance off")
    g2 = Guidance(settings(), law="behavioural")
    g2.set_mission(corridor_mission(), 0.0)
    assert abs(run(g2, 0.5, theta=1.2, p_straight=0.01, y=2.0)[-1].torque_left) > 1.0  # the same inputs: a torque


def test_a_person_following_the_route_exactly_gets_no_torque_from_any_law() -> None:
    for law in ("behavioural", "baseline", "fixed-lambda"):
        g = Guidance(settings(), law=law)
        g.set_mission(corridor_mission(), 0.0)
        out = run(g, 0.5, theta=0.0, p_straight=0.97)
        assert max(abs(o.torque_left) + abs(o.torque_right) for o in out) < 1e-6, law


def test_fixed_lambda_is_the_behavioural_law_at_lambda_one_on_the_routes_reference() -> None:
    s = settings()
    g = Guidance(s, law="fixed-lambda")
    g.set_mission(corridor_mission(), 0.0)
    diff = ErrorDifferentiator()
    w = s.walker
    for k, t in enumerate([0.0, 0.02, 0.04, 0.06]):
        th, alpha = 0.3 - 0.05 * k, 0.02 * k
        out = g.step(inputs(t, theta=th, alpha=alpha, p_straight=None), t)
        law = behavioural_torque(theta=th, v=0.6, alpha_left=alpha, alpha_right=alpha, theta_ref=0.0, kappa_ref=0.0,
                                 epsilon=0.0, gains=Gains.from_settings(s.controller), wheelbase=w.wheelbase_m,
                                 track=w.track_m, diff=diff, t=t, limit=s.controller.torque_limit_nm,
                                 reference_changed=k == 0)  # fmt: skip
        assert out.torque_left == pytest.approx(law.torque_left, abs=1e-9)
        assert out.torque_right == pytest.approx(law.torque_right, abs=1e-9)


def test_an_obstacle_on_the_route_makes_the_detour_the_reference_eps_stays_the_behavioural_maps() -> None:
    fmap = corridor_map()
    g = Guidance(settings(), fmap=fmap)
    g.set_mission(corridor_mission_on(fmap), 0.0)
    assert g.set_obstacle(DynamicObstacle(obstacle_id="p1", x_m=9.0, y_m=2.5, radius_m=0.3, ttl_s=1.0), 0.0) == "accepted"
    out = g.step(inputs(0.0, x=5.0, p_straight=0.9), 0.0)
    assert out.mode == "guiding" and out.diag["detour_id"] == "p1" and out.diag["obstacles"] == 1
    assert out.diag["obstacle_distance_m"] == pytest.approx(4.0)
    assert g.geo is not None and "p1" in g.geo.detours
    d = g.geo.detours["p1"]
    j = len(d.x) // 4
    out = g.step(inputs(0.02, x=float(d.x[j]), y=float(d.y[j]), theta=float(d.theta[j]), p_straight=0.9), 0.02)
    assert abs(out.diag["theta_ref_rad"]) > 0.05  # the detour's heading, not the corridor's 0
    # ε: the confidence in the behavioural map's class there (straight), not in the detour's turn
    assert out.eps == pytest.approx(0.9)
    out = g.step(inputs(1.5, x=float(d.x[j]), y=float(d.y[j]), theta=float(d.theta[j])), 1.5)  # ttl over: dropped
    assert out.diag["obstacles"] == 0 and out.diag["detour_id"] is None and not g.geo.detours


def test_no_safe_detour_is_mode_blocked_zero_torque_and_a_reason_but_never_in_a_danger_zone() -> None:
    fmap = corridor_map(1.3, 3.7)
    ob = DynamicObstacle(obstacle_id="p1", x_m=8.0, y_m=2.5, radius_m=0.3, ttl_s=1.0)
    g = Guidance(settings(), fmap=fmap)
    g.set_mission(corridor_mission_on(fmap), 0.0)
    g.set_obstacle(ob, 0.0)
    # 2.6 s from it at 0.6 m/s (beyond detour_block_s): guidance goes on along the route and says why
    out = g.step(inputs(0.0, x=5.0, theta=-0.4, p_straight=0.1), 0.0)  # a heading the law corrects
    assert out.mode == "guiding" and out.torque_left > 1.0
    assert out.diag["reason"].startswith("no safe detour around p1") and out.diag["reason"].endswith("s away: guiding on")
    out = g.step(inputs(0.1, x=6.0, theta=-0.4, p_straight=0.1), 0.1)  # under a second from it: steering stops
    assert out.mode == "blocked" and (out.torque_left, out.torque_right) == (0.0, 0.0)
    assert out.diag["reason"].startswith("no safe detour around p1") and "walls" in out.diag["reason"]
    ring = [[0.0, 0.0], [21.0, 0.0], [21.0, 5.0], [0.0, 5.0], [0.0, 0.0]]
    g = Guidance(settings(), fmap=fmap)
    g.set_mission(corridor_mission_on(fmap, danger=[ring]), 0.0)
    g.set_obstacle(ob, 0.0)
    out = g.step(inputs(0.0, x=6.0, theta=-0.4, p_straight=0.1), 0.0)
    assert out.mode == "guiding" and out.torque_left > 1.0  # inside a danger zone guidance goes on (on the route)


def test_a_mission_on_another_map_gets_no_wall_checked_detour() -> None:
    fmap = corridor_map()
    g = Guidance(settings(), fmap=fmap)
    g.set_mission(corridor_mission(), 0.0)  # map hash "test": not the corridor's
    g.set_obstacle(DynamicObstacle(obstacle_id="p1", x_m=9.0, y_m=2.5, radius_m=0.3), 0.0)
    out = g.step(inputs(0.0, x=6.5), 0.0)
    assert out.mode == "blocked" and "no map" in out.diag["reason"]


def test_absurd_obstacles_are_rejected_or_capped_counted_and_change_no_torque() -> None:
    import msgpack

    from shared.bus.messages import DecodeError, decode

    nan = msgpack.packb({"schema": 1, "robot_id": "walker1", "stamp_s": 1.0, "obstacle_id": "x", "x_m": float("nan"),
                         "y_m": 0.0, "radius_m": 0.3})  # fmt: skip
    with pytest.raises(DecodeError):
        decode(nan, DynamicObstacle)
    for bad in ({"vx_mps": 300.0}, {"radius_m": 50.0}, {"cov": [1.0] * 5}, {"cov": [-1.0] * 16}, {"ttl_s": 1e9}):
        raw = msgpack.packb({"schema": 1, "robot_id": "walker1", "stamp_s": 1.0, "obstacle_id": "x", "x_m": 1.0,
                             "y_m": 0.0, "radius_m": 0.3, **bad})  # fmt: skip
        with pytest.raises(DecodeError):
            decode(raw, DynamicObstacle)
    fmap = corridor_map()
    s = settings()
    calm, g = Guidance(s, fmap=fmap), Guidance(s, fmap=fmap)
    for x in (calm, g):
        x.set_mission(corridor_mission_on(fmap), 0.0)
        x.step(inputs(0.0, x=5.0), 0.0)
    outcomes: dict[str, int] = {}

    def put(o: DynamicObstacle) -> None:
        k = g.set_obstacle(o, 0.01)
        outcomes[k] = outcomes.get(k, 0) + 1

    put(DynamicObstacle(obstacle_id="far", x_m=10_000.0, y_m=2.5, radius_m=0.3))
    for i in range(1000):  # 1,000 at once, none in the way (12–14 m beside the corridor's route)
        put(DynamicObstacle(obstacle_id=f"o{i}", x_m=5.0 + (i % 7), y_m=14.5 - (i % 3) * 0.7, radius_m=0.3, ttl_s=3600.0))
    cap = s.controller.max_obstacles
    assert outcomes["rejected.far"] == 1 and len(g.state.obstacles) == cap
    assert outcomes.get("accepted", 0) + outcomes.get("evicted", 0) + outcomes.get("rejected.cap", 0) == 1000
    assert outcomes.get("accepted", 0) == cap
    assert max(e for _o, e in g.state.obstacles.values()) <= 0.01 + s.controller.obstacle_max_ttl_s  # ttl capped
    for k in range(50):
        t = 0.02 * (k + 1)
        a = calm.step(inputs(t, x=5.0 + 0.012 * k, theta=-0.3, p_straight=0.2), t)
        b = g.step(inputs(t, x=5.0 + 0.012 * k, theta=-0.3, p_straight=0.2), t)
        assert (b.torque_left, b.torque_right) == (a.torque_left, a.torque_right) and b.mode == a.mode == "guiding"


def test_unknown_law_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="unknown guidance law 'magic'"):
        Guidance(settings(), law="magic")


def test_non_finite_inputs_cannot_produce_a_torque() -> None:
    g = Guidance(settings())
    g.set_mission(corridor_mission(), 0.0)
    out = g.step(inputs(0.0, theta=math.pi / 3, p_straight=0.0), 0.0)
    assert math.isfinite(out.torque_left) and abs(out.torque_left) <= g.settings.controller.torque_limit_nm


def test_the_windows_reference_is_computed_once_per_confidence_and_again_when_detours_change() -> None:
    fmap = corridor_map()
    g = Guidance(settings(), fmap=fmap)
    g.set_mission(corridor_mission_on(fmap), 0.0)
    assert g.geo is not None
    calls: list[tuple[float, float]] = []
    original = g.geo.reference

    def counting(x: float, y: float, theta: float, *, detour: bool = True):  # type: ignore[no-untyped-def]
        if not detour:
            calls.append((x, y))
        return original(x, y, theta, detour=detour)

    g.geo.reference = counting  # type: ignore[method-assign]
    fresh = Guidance(settings(), fmap=fmap)  # the same steps with the reference recomputed every time
    fresh.set_mission(corridor_mission_on(fmap), 0.0)
    c = conf(0.6, x=4.0)
    for k in range(6):
        t = 0.02 * k
        inp = inputs(t, x=4.0 + 0.05 * k, theta=0.1 * k - 0.2)
        inp = GuidanceInputs(pose=inp.pose, pose_t=t, wheels=inp.wheels, wheels_t=t, confidence=c, confidence_t=t)
        fresh._wref = None
        a, b = g.step(inp, t), fresh.step(inp, t)
        assert (a.torque_left, a.torque_right, a.eps) == (b.torque_left, b.torque_right, b.eps)
    assert calls == [(4.0, 2.5)]  # one confidence: one window reference
    inp = inputs(0.2, x=4.5, p_straight=0.6)  # a new confidence message
    g.step(inp, 0.2)
    g.step(inp, 0.22)
    assert len(calls) == 2
    g.geo.detours = {}  # the detours changed (a rejoin's heading follows them): computed again
    g.step(inp, 0.24)
    assert len(calls) == 3
