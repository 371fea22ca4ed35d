"""Robust planning under contact noise: expected gains are a gains table the exact solvers optimise."""

import numpy as np
import pytest

from contact_planner.planning.contact_noise import hamming_radius, realised_sets, transition_weights
from contact_planner.planning.planner import Planner
from contact_planner.planning.request import PlanRequest
from contact_planner.solvers import domain_walls


@pytest.fixture(scope="module")
def planner():
    return Planner("hexapod", grid=9)


def test_transition_weights_are_distributions():
    pats = np.array([[1, 1, 0, 1], [0, 1, 1, 1]], bool)
    r = hamming_radius(4, 0.1)
    sets = realised_sets(pats, r)
    w = transition_weights(pats, sets, 0.1, r)
    assert np.allclose(w.sum(1), 1)
    own = [np.flatnonzero((sets == p).all(1))[0] for p in pats]
    assert w[0].argmax() == own[0] and w[1].argmax() == own[1]
    one_flip = ((sets ^ pats[0]).sum(1) == 1)
    assert np.allclose(w[0, one_flip], w[0, own[0]] * 0.1 / 0.9)
    assert hamming_radius(6, 0.0) == 0 and hamming_radius(6, 0.2) >= 3


def test_small_noise_tends_to_nominal(planner):
    path = planner.path(PlanRequest())
    nominal = planner.displacements(path, "potential")
    noisy = planner.displacements(path, "potential", 1e-4)
    assert np.abs(noisy - nominal).max() < 5e-3 * np.abs(nominal).max()
    big = planner.displacements(path, "potential", 0.2)
    assert np.abs(big - nominal).max() > 0.05 * np.abs(nominal).max()


def test_robust_optimum_beats_nominal_under_noise(planner):
    p = 0.15
    nominal = planner.plan(PlanRequest(direction="lateral", contact_switches=4))
    robust = planner.plan(PlanRequest(direction="lateral", contact_switches=4, contact_noise=p))
    g_noisy = planner.gains(robust.request)
    g_nom = planner.gains(nominal.request)
    from contact_planner.core.gait import robot_labels

    lab_n = robot_labels(planner.robot, nominal.gait)
    lab_r = robot_labels(planner.robot, robust.gait)
    cols = np.arange(len(lab_n))
    assert robust.gait.objective == pytest.approx(g_noisy[lab_r, cols].sum())
    assert g_noisy[lab_r, cols].sum() >= g_noisy[lab_n, cols].sum() - 1e-12
    assert g_nom[lab_n, cols].sum() >= g_nom[lab_r, cols].sum() - 1e-12
    assert robust.gait.objective == pytest.approx(domain_walls.solve(g_noisy, 4).objective, abs=1e-12)
    assert robust.gait.notes["contact_noise"]["off_rules"] > 0  # sets outside the rules were evaluated
