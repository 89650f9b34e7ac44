"""Run metrics and the study summary on synthetic records."""

import numpy as np
import pytest

from shared.sim.metrics import RunRecord, mode_code, run_metrics, summary, table, time_vs_unguided


def record(profile="diligent", controller="behavioural", torque_on=(2.0, 4.0), dis=(), danger=(), coll=0, goal=True,
           person=0, first_window=0.0, lam=0.2):
    t = np.arange(0.0, 10.0, 0.01)
    tau = np.where((t >= torque_on[0]) & (t < torque_on[1]), 1.0, 0.1)
    torque = np.column_stack([t, tau, -tau])
    x = t * 1.0
    y = np.where((t > 5) & (t < 6), 0.4, 0.0)
    truth = np.column_stack([t, x, y, np.zeros_like(t)])
    modes = np.full(len(t), mode_code("guiding"), float)
    for a, b in dis:
        modes[(t >= a) & (t < b)] = mode_code("disengaged")
    dz = np.zeros(len(t))
    for a, b in danger:
        dz[(t >= a) & (t < b)] = 1.0
    diag = np.column_stack([t, modes, np.full(len(t), lam), np.full(len(t), 1 - lam), dz])
    loc = np.column_stack([t, np.full(len(t), 0.05)])
    events = [(8.0, "goal", "")] if goal else []
    events += [(3.0 + i, "collision", "") for i in range(coll)]
    return RunRecord(map="cross", profile=profile, controller=controller, person=person, torque=torque, truth=truth, loc_err=loc,
                     diag=diag, route=np.array([[0.0, 0.0], [20.0, 0.0]]), goal=(8.0, 0.0), events=events,
                     duration_s=10.0, first_window_s=first_window)  # fmt: skip


def test_run_metrics():
    m = run_metrics(record(dis=[(1, 2), (6, 7)], danger=[(6.5, 8)], coll=2), perception_threshold_nm=0.5)
    assert m["goal_reached"] and m["goal_time_s"] == 8.0
    assert m["intervention_fraction"] == pytest.approx(0.2, abs=0.002)
    assert m["rms_torque_nm"] == pytest.approx(np.sqrt(0.2 * 1.0 + 0.8 * 0.01), abs=1e-3)
    assert m["max_route_distance_m"] == pytest.approx(0.4)
    assert m["disengagements"] == 2 and m["disengaged_s"] == pytest.approx(2.0, abs=0.02)
    assert m["disengaged_in_danger_s"] == pytest.approx(0.5, abs=0.02)
    assert m["collisions"] == 2 and m["localisation_rms_m"] == pytest.approx(0.05)
    # a higher threshold: nothing counts
    assert run_metrics(record(), perception_threshold_nm=1.5)["intervention_fraction"] == 0.0


def test_goal_from_truth_when_no_event():
    m = run_metrics(record(goal=False))
    assert m["goal_reached"] and m["goal_time_s"] == pytest.approx(7.5, abs=0.02)  # first within 0.5 m of (8, 0)


def test_summary_and_goals():
    runs = [
        run_metrics(record("diligent", "behavioural", (0, 0.1))),
        run_metrics(record("alternative", "behavioural", (0, 0.3))),
        run_metrics(record("deviating", "behavioural", (0, 3.0))),
        run_metrics(record("forcing", "behavioural", (0, 5.0), dis=[(5, 8)])),
        run_metrics(record("diligent", "baseline", (0, 4.0))),
        run_metrics(record("alternative", "baseline", (0, 6.0))),
    ]
    s = summary(runs)
    assert s["intervention_ratio_ours_vs_baseline_compliant"] == pytest.approx(0.02 / 0.5, rel=0.05)
    assert s["deviating_vs_diligent_intervention_ours"] == pytest.approx(30.0, rel=0.05)
    assert s["goal_reached_fraction"] == {"baseline": 1.0, "behavioural": 1.0}
    assert s["localisation_rms_m"] == pytest.approx(0.05)
    assert s["goals"] == {"ratio_le_0.2": True, "deviating_vs_diligent_ge_3": True, "yielding_deviating_reaches_goal": True,
                          "forcing_disengages_outside_danger": True, "guidance_kept_in_danger_zones": None,
                          "no_collisions": True, "localisation_rms_le_0.10": True}  # fmt: skip
    bad = summary([run_metrics(record("forcing", "behavioural", dis=[(5, 8)], danger=[(4, 9)]))])
    assert bad["goals"]["forcing_disengages_outside_danger"] is False and bad["goals"]["ratio_le_0.2"] is None
    assert bad["goals"]["guidance_kept_in_danger_zones"] is False and bad["disengaged_in_danger_s_ours"] > 0
    kept = summary([run_metrics(record("reckless", "behavioural", dis=[(1, 3)], danger=[(4, 9)]))])
    assert kept["goals"]["guidance_kept_in_danger_zones"] is True and kept["danger_zone_s_ours"] > 0
    assert "diligent" in table(runs) and "interv" in table(runs)


def test_a_population_pools_its_people_and_every_person_must_meet_the_run_goals():
    def person(k, alt_on, forcing_dis=((5, 8),)):
        return [
            run_metrics(record("diligent", "behavioural", (0, 0.1), person=k)),
            run_metrics(record("alternative", "behavioural", (0, alt_on), person=k)),
            run_metrics(record("diligent", "baseline", (0, 4.0), person=k)),
            run_metrics(record("alternative", "baseline", (0, 6.0), person=k)),
            run_metrics(record("forcing", "behavioural", (0, 5.0), dis=forcing_dis, person=k)),
        ]

    runs = person(0, 0.3) + person(1, 2.9)
    s = summary(runs)
    assert s["people"] == 2 and runs[5]["person"] == 1
    assert s["intervention_ratio_by_person"] == [pytest.approx(0.02 / 0.5, rel=0.05), pytest.approx(0.15 / 0.5, rel=0.05)]
    assert s["intervention_ratio_ours_vs_baseline_compliant"] == pytest.approx(0.085 / 0.5, rel=0.05)
    assert s["intervention_by_profile"]["alternative"]["behavioural"] == pytest.approx(0.16, abs=0.002)
    assert s["goals"]["forcing_disengages_outside_danger"] is True
    assert "person" in table(runs).splitlines()[0]
    # one forcing person who never disengaged fails the goal for the population
    assert summary(person(0, 0.3) + person(1, 0.3, forcing_dis=()))["goals"]["forcing_disengages_outside_danger"] is False
    one = summary(person(0, 0.3))
    assert "people" not in one and "person" not in table(person(0, 0.3)).splitlines()[0]


def test_the_time_before_the_first_window_is_scored_for_no_controller():
    # torque above the threshold during 2-4 s; the first window at 4 s: nothing of it is scored, for any law
    for ctrl in ("behavioural", "baseline"):
        m = run_metrics(record("diligent", ctrl, torque_on=(2.0, 4.0), first_window=4.0))
        assert m["intervention_fraction"] == 0.0 and m["pre_window_s"] == 4.0 and m["degraded_s"] == 4.0
        whole = run_metrics(record("diligent", ctrl, torque_on=(2.0, 4.0), first_window=0.0))
        assert whole["intervention_fraction"] == pytest.approx(0.2, abs=0.002)  # would be this if it were scored
    none = run_metrics(record(first_window=None))
    assert none["intervention_fraction"] is None and none["pre_window_s"] == 10.0  # no window at all: not 0


def test_thresholds_mean_torque_graded_lambda_and_torque_steps():
    m = run_metrics(record(torque_on=(2.0, 4.0), lam=0.5))
    assert m["intervention_at"] == {"0.25": pytest.approx(0.2, abs=0.002), "0.5": pytest.approx(0.2, abs=0.002), "1": 0.0}
    assert m["mean_abs_torque_nm"] == pytest.approx(0.2 * 1.0 + 0.8 * 0.1, abs=2e-3)
    assert m["graded_fraction"] == 1.0 and run_metrics(record(lam=0.0))["graded_fraction"] == 0.0
    assert m["max_torque_step_nm"] == pytest.approx(0.9)


def test_ratios_have_no_floor_and_keep_numerator_and_denominator():
    runs = [run_metrics(record("diligent", "behavioural", (0, 0))), run_metrics(record("deviating", "behavioural", (0, 3.0))),
            run_metrics(record("diligent", "baseline", (0, 4.0))), run_metrics(record("rough", "behavioural", (0, 1.0))),
            run_metrics(record("rough", "baseline", (0, 5.0)))]  # fmt: skip
    s = summary(runs)
    assert s["deviating_vs_diligent"] == {"value": None, "numerator": pytest.approx(0.3, abs=0.005), "denominator": 0.0}
    assert s["goals"]["deviating_vs_diligent_ge_3"] is True  # 0.3 ≥ 3 × 0
    assert s["intervention_ratio_rough"]["value"] == pytest.approx(0.2, abs=0.01)
    assert s["intervention_ratio_compliant"]["numerator"] == 0.0


def test_time_to_goal_is_compared_with_the_same_person_unguided():
    def run(ctrl: str, person: int, t: float | None) -> dict:
        return {"map": "m", "profile": "track", "controller": ctrl, "person": person, "goal_reached": t is not None,
                "goal_time_s": t}

    runs = [run("unguided", 0, 10.0), run("unguided", 1, 20.0), run("unguided", 2, None),
            run("behavioural", 0, 10.0), run("behavioural", 1, 30.0), run("behavioural", 2, 5.0),
            run("baseline", 0, None), run("baseline", 1, 20.0)]  # fmt: skip
    t = time_vs_unguided(runs)
    # person 2 never got home alone: not compared; person 0 missed under the baseline: counted as missed
    assert t["behavioural"] == {"people": 2, "missed": 0, "median": 1.25, "p90": pytest.approx(1.45), "max": 1.5}
    assert t["baseline"] == {"people": 1, "missed": 1, "median": 1.0, "p90": 1.0, "max": 1.0}
    assert time_vs_unguided([r for r in runs if r["controller"] != "unguided"]) == {}


# ---------------------------------------------------------------------- among other people
def crowd_record(*, back_at: float | None = 7.0, contact: bool = False, role: str = "crossing") -> RunRecord:
    """The walker along y = 0 at 1 m/s (heading 0, footprint 0.3 ahead): it swerves to y = 0.5 from t = 4 and is back
    on the route from ``back_at`` (None: never); a person stands at (5.3, −0.6) from t = 3 to 7 s."""
    rec = record()
    t = rec.truth[:, 0]
    y = np.where((t > 4.0) & ((t < back_at) if back_at is not None else True), 0.5, 0.0)
    rec.truth = np.column_stack([t, t * 1.0, y, np.zeros_like(t)])
    pt = np.arange(3.0, 7.0, 0.05)
    rec.peds = np.column_stack([pt, np.zeros_like(pt), np.full_like(pt, 5.3), np.full_like(pt, -0.6), np.full_like(pt, 0.25)])
    rec.ped_ids, rec.ped_roles = ["p1"], [role]
    hit = (5.0, "pedestrian", "contact with pedestrian p1 at (5.00,0.50) t=5.00s v=0.00")
    rec.events = [*rec.events, *([hit] if contact else [])]
    rec.obstacles = np.column_stack([t, np.ones_like(t), ((t > 3.5) & (t < 6.0)).astype(float)])
    return rec


def test_the_gap_to_each_person_contacts_detour_time_and_the_rejoin_distance() -> None:
    m = run_metrics(crowd_record(), 0.5, 0.5)
    (p,) = m["pedestrians"]
    # at t = 5 the footprint is at (5.3, 0.5), 1.1 m from the person: 1.1 − 0.25 − 0.33
    assert p["min_gap_m"] == pytest.approx(1.1 - 0.25 - 0.33, abs=0.01) and p["t_min_s"] == pytest.approx(5.0, abs=0.06)
    assert p["contacts"] == 0 and p["role"] == "crossing" and m["pedestrian_collisions"] == 0
    # back within 0.3 m of the route at t = 7: 2 m along and the 0.5 m step back (travelled distance)
    assert p["rejoin_m"] == pytest.approx(2.5, abs=0.05) and p["rejoin_s"] == pytest.approx(2.0, abs=0.05)
    assert m["max_rejoin_m"] == pytest.approx(2.5, abs=0.05) and m["min_crossing_gap_m"] == m["min_pedestrian_gap_m"]
    assert m["detour_s"] == pytest.approx(2.5, abs=0.05) and m["obstacles_max"] == 1 and m["blocked_s"] == 0.0


def test_a_contact_a_walker_that_never_comes_back_and_a_close_oncoming_person_fail_the_goals() -> None:
    runs = [run_metrics(crowd_record(back_at=None, contact=True), 0.5, 0.5),
            run_metrics(crowd_record(role="oncoming"), 0.5, 0.5)]  # fmt: skip
    assert runs[0]["pedestrian_collisions"] == runs[0]["pedestrian_collisions_standing"] == 1 and runs[0]["max_rejoin_m"] is None
    assert runs[1]["min_crossing_gap_m"] is None and runs[1]["min_pedestrian_gap_m"] == pytest.approx(0.52, abs=0.01)
    s = summary(runs)
    ped, g = s["pedestrian"], s["goals"]
    assert ped["pedestrian_collisions"] == 1 and ped["runs_never_rejoined"] == 1 and ped["max_rejoin_m"] is None
    assert g["no_pedestrian_collisions"] is False and g["rejoin_within_3m"] is False
    assert g["min_crossing_gap_ge_0.5"] is True  # 0.52 m
    never_away = crowd_record(back_at=4.0)  # the walker never leaves the route: it passes the person at 0.6 − 0.58
    near = summary([run_metrics(never_away, 0.5, 0.5)])
    assert near["pedestrian"]["max_rejoin_m"] == 0.0 and near["goals"]["min_crossing_gap_ge_0.5"] is False
    assert near["goals"]["no_pedestrian_collisions"] and near["goals"]["rejoin_within_3m"]
    assert "min gap[m]" in table(runs)
