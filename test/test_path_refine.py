"""Free-path refinement with the contacts fixed (path_refine): its pieces against the planner's own, and
that a refinement round gains travel while every check of the plan still holds."""

import math

import numpy as np
import pytest

from contact_planner.core import limits, se2
from contact_planner.core.path import ShapePath
from contact_planner.core.robot import load_robot
from contact_planner.model import loads, path_elements
from contact_planner.planning import path_refine, path_search
from contact_planner.planning.true_model import TrueModelPlanner


@pytest.fixture(scope="module")
def robot():
    return load_robot("hexapod")


@pytest.fixture(scope="module")
def tp(robot):
    return TrueModelPlanner(robot)


def _random_path(rng, samples, harmonics=3, size=0.5):
    x = np.concatenate([rng.normal(0, 0.2, 2), rng.normal(0, size, 4 * harmonics) / np.repeat(
        np.arange(1, harmonics + 1), 4)])
    return x, path_search.vector_path(x, samples)


@pytest.mark.parametrize("seed", range(4))
def test_labelled_cycles_equal_the_segment_table_composed(robot, seed):
    rng = np.random.default_rng(seed)
    paths = [_random_path(rng, 12)[1] for _ in range(3)]
    labels = rng.integers(0, len(robot.patterns), 12)
    got = path_elements.labelled_cycles(robot, paths, robot.patterns, labels, steps=3)
    for p, g in zip(paths, got, strict=True):
        table = path_elements.segment_table(robot, p, steps=3)
        np.testing.assert_allclose(g, se2.compose_labels(table, labels), atol=1e-12)


@pytest.mark.parametrize("seed", range(6))
def test_linear_limits_are_the_admissibility_rules(robot, seed):
    """A x <= b on the same phases decides as limits.admissibility, for paths near the limits."""
    rng = np.random.default_rng(100 + seed)
    a, b = path_refine.linear_limits(robot, 3, 4.0, 0.5, dense=720)
    agree = 0
    for _ in range(40):
        x, p = _random_path(rng, 24, size=rng.uniform(0.3, 1.6))
        adm = limits.admissibility(robot, p, 4.0, limit_margin_deg=0.5, dense=720)
        assert bool((a @ x <= b + 1e-12).all()) == adm["ok"]
        agree += adm["ok"]
    assert 0 < agree < 40  # both outcomes were tried


def test_stance_margins_are_the_segment_margins_of_the_labels(robot):
    rng = np.random.default_rng(7)
    _, p = _random_path(rng, 16)
    labels = rng.integers(0, len(robot.patterns), 16)
    got = path_refine.stance_margins(robot, [p], labels, steps=8)[0].reshape(16, 9).min(-1)
    want = loads.segment_margins(robot, p, steps=8)[labels, np.arange(16)]
    np.testing.assert_allclose(got, want, atol=1e-12)


@pytest.mark.parametrize("stable", [None, 0.0])
def test_refinement_gains_travel_and_keeps_every_check(robot, tp, stable):
    """On the circle of radius 60 deg (lateral, K = 4) one budget of refinement moves the path and gains
    travel; the result is a plan: re-simulated, inside the limits, on course, within the rotation bound."""
    start = tp.plan(ShapePath.circle(math.radians(60), 24), "lateral", 4, 0.05, stable=stable)
    better, lines = [], []
    best, rep = path_refine.refine(tp, start, 3, stable=stable, budget_s=25.0, max_rounds=2, progress=lines.append,
                                   on_best=better.append)
    assert best.along_bl > start.along_bl + 0.02, rep
    # every better plan reported as found (the best so far for a caller), the progress lines to the callable
    assert better and better[-1] is best and all(
        b.along_bl > a.along_bl for a, b in zip([start, *better[:-1]], better, strict=True))
    assert 1 <= len(lines) <= len(rep["rounds"]) - 1  # a line per round that planned
    assert all(t.startswith("[path refine lateral] round") for t in lines)
    assert rep["rounds"][0]["along_bl"] == start.along_bl and len(rep["rounds"]) >= 2
    adm = limits.admissibility(robot, best.path, 4.0, limit_margin_deg=0.0)
    assert adm["ok"], adm
    fine = best.path.shapes(np.linspace(0, 2 * np.pi, 20000)) @ robot.basis.T  # finer than any trajectory
    assert np.abs(fine).max() <= robot.joint_limit
    assert abs(best.simulated["dtheta_rad"]) <= 0.05 and abs(best.direction_error_deg) <= 2.0
    sim = path_elements.simulate_labels(robot, best.path, robot.patterns, best.labels)
    assert sim["dy_bl"] == pytest.approx(best.simulated["dy_bl"], abs=1e-9)
    if stable is not None:
        assert best.stability["min_margin_m"] >= 0 and best.stability["stable_fraction"] == 1.0


def test_refinement_out_of_time_returns_the_plan_it_was_given(robot, tp):
    start = tp.plan(ShapePath.circle(math.radians(60), 24), "lateral", 4, 0.05)
    best, rep = path_refine.refine(tp, start, budget_s=1e-9, progress=False)
    assert best is start and rep["refined_bl"] == start.along_bl


def test_refinement_refuses_a_turning_request(robot, tp):
    start = tp.plan(ShapePath.circle(math.radians(60), 24), "turn", 4, None)
    with pytest.raises(ValueError, match="travel directions"):
        path_refine.refine(tp, start, progress=False)


def test_optimise_refuses_a_robot_with_too_many_patterns_with_the_reason():
    centipede = load_robot("centipede")
    assert len(centipede.patterns) > path_refine.MAX_OPTIMISE_PATTERNS
    with pytest.raises(ValueError, match="at most 64 contact patterns: centipede has"):
        path_refine.optimise(TrueModelPlanner(centipede), "lateral", 6, budget_s=5.0, progress=False)
