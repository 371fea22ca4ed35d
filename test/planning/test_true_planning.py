"""Planner.plan dispatch to the true model: field_model true, stable, library, path search, refusals."""

import numpy as np
import pytest

from contact_planner.core import limits
from contact_planner.model.simulate import simulate_gait
from contact_planner.planning import path_search, true_dispatch
from contact_planner.planning.request import PlanningError, PlanRequest


@pytest.fixture()
def library_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("CONTACT_PLANNER_CACHE", str(tmp_path))
    return tmp_path


def test_true_model_plan_reports_both_models_and_serves_from_the_library(planner, library_dir):
    req = PlanRequest(direction="lateral", contact_switches=4, field_model="true", max_rotation=0.05, samples=24)
    res = planner.plan(req)
    g = res.gait
    assert g.field_model == "true" and g.samples == 24
    tm = g.notes["true_model"]
    sim = simulate_gait(planner.robot, g, cycles=1).info["cycle_single"]
    assert sim.dy_bl == pytest.approx(g.predicted.dy_bl, abs=1e-4)  # the gait's prediction is the simulation
    assert abs(sim.dtheta_rad) <= 0.05
    assert set(tm["fast_model_prediction"]) == {"potential", "line"}
    assert 0 <= tm["stability"]["stable_fraction"] <= 1
    again = planner.plan(PlanRequest(direction="lateral", contact_switches=4, field_model="true", max_rotation=0.05,
                                     samples=24, from_library=True))
    assert again.gait.labels == g.labels and again.gait.patterns == g.patterns
    assert again.gait.notes["from_library"] and again.gait.solve_time_s < 0.5
    assert list(library_dir.glob("gait_library/*.json"))


def test_missing_library_entry_is_a_clear_error(planner, library_dir):
    with pytest.raises(PlanningError, match="no library entry"):
        planner.plan(PlanRequest(direction="forward", contact_switches=2, field_model="true", from_library=True))


def test_stable_fast_plan_uses_only_statically_stable_stances(planner):
    res = planner.plan(PlanRequest(direction="lateral", contact_switches=4, stable=True, stable_margin=0.0))
    st = res.gait.notes["true_model"]["stability"]
    assert st["stable_fraction"] == 1.0 and st["min_margin_m"] >= 0
    free = planner.plan(PlanRequest(direction="lateral", contact_switches=4))
    assert free.gait.notes["true_model"]["stability"]["min_margin_m"] < 0
    assert "simulated" in free.gait.notes["true_model"]  # fast gaits report their true-model value too


def test_requests_the_true_model_cannot_serve_are_refused(planner):
    with pytest.raises(PlanningError, match="field_model"):
        planner.plan(PlanRequest(direction="lateral", contact_switches=4, load_model="static"))
    with pytest.raises(PlanningError, match="pair"):
        planner.plan(PlanRequest(direction="lateral", contact_switches=4, field_model="true", pair=True))


def test_path_search_keeps_the_seed_or_improves_and_stays_admissible(planner):
    res = path_search.search(planner.robot, "lateral", 4, 0.05, budget_s=600.0, max_evaluations=24,
                             search_samples=16, samples=16, progress=False)  # the budget in evaluations
    assert res["coarse_bl"] >= res["seed_coarse_bl"] - 1e-12
    assert len(res["seed_scores_bl"]) == 2 and res["seed_coarse_bl"] == max(res["seed_scores_bl"])
    assert res["admissibility"]["ok"]
    p = res["path"]
    assert p.kind == "fourier" and p.samples == 16
    tau = np.linspace(0, 2 * np.pi, 50)
    assert np.abs(p.shapes(tau)).max() <= planner.robot.joint_limit


@pytest.mark.parametrize("turns", [1, 2, 3])
def test_widest_circle_traversed_turns_times_is_on_the_admissible_boundary(planner, turns):
    robot = planner.robot
    p = path_search.widest_circle(robot, 48, 3, turns=turns, fraction=1.0)
    tau = np.linspace(0, 2 * np.pi, 7, endpoint=False)
    np.testing.assert_allclose(p.shapes(tau), p.shapes(tau + 2 * np.pi / turns), atol=1e-12)  # period 2 pi / turns
    radius = np.linalg.norm(p.shapes(tau), axis=-1)
    np.testing.assert_allclose(radius, radius[0], rtol=1e-12)  # a centred circle
    x = path_search.path_vector(p, 3)
    assert limits.admissibility(robot, path_search.vector_path(path_search.scaled(x, 1 - 1e-6), 48))["ok"]
    assert not limits.admissibility(robot, path_search.vector_path(path_search.scaled(x, 1 + 1e-6), 48))["ok"]
    with pytest.raises(ValueError, match="harmonics"):
        path_search.widest_circle(robot, 48, 1, turns=2)


@pytest.mark.parametrize("period_s", [4.0, 2.0])
def test_boundary_scale_puts_a_path_on_the_active_limit(planner, period_s):
    """At a 4 s cycle the joint limit binds the widest ellipse, at 2 s the servo speed: the scaled path is
    admissible and a hair larger is not."""
    from contact_planner.core.path import ShapePath

    robot = planner.robot
    p = ShapePath.ellipse(0.5, 0.3, 24, centre=(0.2, -0.1), rotation=0.4)
    x = path_search.path_vector(p, 2)
    s, which = limits.boundary_scale(robot, p, period_s)
    assert which == ("joint limit" if period_s == 4.0 else "servo speed")
    inside = limits.admissibility(robot, path_search.vector_path(path_search.scaled(x, s * (1 - 1e-9)), 24),
                                       period_s)
    outside = limits.admissibility(robot, path_search.vector_path(path_search.scaled(x, s * (1 + 1e-6)), 24),
                                        period_s)
    assert inside["ok"] and not outside["ok"]


def test_model_sweep_reports_each_models_optimum_and_its_simulated_cycle(planner):
    from contact_planner.reports.model_sweep import sweep_models

    rows = sweep_models(planner, PlanRequest(robot="hexapod", direction="lateral"), 2, 3, ("potential", "true"))
    assert [r["switches"] for r in rows] == [2, 3]
    for r in rows:
        # the true model's value is its simulated cycle; the fast model's prediction is not
        assert r["true"]["simulated_bl"] == pytest.approx(r["true"]["value_bl"], abs=1e-6)
        assert r["potential"]["simulated_bl"] != pytest.approx(r["potential"]["value_bl"], abs=1e-3)
        assert r["true"]["switches_used"] <= r["switches"]


def test_path_optimise_request_runs_both_seed_arms_and_returns_a_replayable_gait(planner, library_dir):
    """PlanGait path "optimise" (what /plan_gait serves): both seed arms run inside the budget, the gait
    replays to its reported value and stays inside the limits."""
    from contact_planner.core.path import ShapePath

    req = PlanRequest(direction="lateral", contact_switches=4, field_model="true", path="optimise", budget=8,
                      samples=16, max_rotation=0.05)
    res = planner.plan(req)
    g = res.gait
    info = g.notes["true_model"]["path_search"]
    assert len(info["arms"]) == 2 and info["arm"] in (0, 1)
    assert info["evaluations_used"] <= 8 and info["budget"] == 8 and not info["capped"]
    assert g.notes["true_model"]["along_bl"] >= max(a["along_bl"] for a in info["arms"]) - 1e-12
    sim = simulate_gait(planner.robot, g, cycles=1).info["cycle_single"]
    assert sim.dy_bl == pytest.approx(g.predicted.dy_bl, abs=1e-4) and abs(sim.dtheta_rad) <= 0.05
    path = ShapePath.from_dict(g.to_dict()["path"])
    assert limits.admissibility(planner.robot, path, 4.0, limit_margin_deg=0.0)["ok"]
    # the search's runners-up ride along (for physics.repair to rank in MuJoCo), never in the JSON
    alts = res.alternatives
    assert 1 <= len(alts) <= true_dispatch.MAX_ALTERNATIVES and "alternatives" not in res.to_dict()
    values = [a.gait.notes["true_model"]["along_bl"] for a in alts]
    assert values == sorted(values, reverse=True) and max(values) <= g.notes["true_model"]["along_bl"] + 1e-12
    for a in alts:
        assert abs(a.gait.notes["true_model"]["direction_error_deg"]) <= 2.0


def test_readme_target_case_on_the_atlas_boundary_plans(planner, library_dir):
    """Issue 11's target case as the README gives it (circle 90 = the atlas's own range, lateral, K 6,
    |rotation| <= 0.05 rad, issue 11's physics: equal loads, no stability check): the re-aimed path lies on the
    atlas boundary, inside it, and plans with the fast-model predictions beside it."""
    res = planner.plan(PlanRequest(direction="lateral", contact_switches=6, field_model="true", max_rotation=0.05,
                                   path="circle:90", load_model="equal", stable=False))
    g = res.gait
    assert abs(g.predicted.dtheta_rad) <= 0.05 and g.predicted.dy_bl > 0.5
    assert set(g.notes["true_model"]["fast_model_prediction"]) == {"potential", "line"}


class _Plan:
    def __init__(self, along, labels, per_second=0.0):
        self.along_bl, self.per_second_bl, self.labels = along, per_second, np.array(labels)


def test_alternatives_are_the_distinct_runners_up_best_first():
    chosen = _Plan(0.5, [0, 1])
    plans = [_Plan(0.3, [0, 2]), chosen, _Plan(0.5, [0, 1]), _Plan(0.45, [1, 2]), _Plan(0.45, [1, 2]),
             _Plan(0.45, [2, 2]), _Plan(0.2, [0, 0]), _Plan(0.1, [1, 1])]
    alts = true_dispatch.alternatives(chosen, plans)
    assert [(a.along_bl, a.labels.tolist()) for a in alts] == [(0.45, [1, 2]), (0.45, [2, 2]), (0.3, [0, 2]),
                                                               (0.2, [0, 0])]  # chosen and repeats out, at most 4
    assert true_dispatch.alternatives(chosen, [chosen]) == []
    by_speed = true_dispatch.alternatives(chosen, [_Plan(0.1, [3], 2.0), _Plan(0.4, [4], 1.0)], "per-second")
    assert [a.per_second_bl for a in by_speed] == [2.0, 1.0]
