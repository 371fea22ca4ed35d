"""Every exact solver against brute force and the C(M, K) enumeration, on random instances."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from contact_planner.core.ring import arcs_of, switches_of
from contact_planner.solvers import Constraints, brute, domain_walls, greedy, potts, ring_dp
from contact_planner.solvers.base import labelling_value

finite = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)


@st.composite
def tiny_tables(draw):
    n = draw(st.integers(1, 3))
    m = draw(st.integers(2, 6))
    return draw(arrays(np.float64, (n, m), elements=finite))


@st.composite
def moderate_tables(draw):
    n = draw(st.integers(1, 12))
    m = draw(st.integers(4, 16))
    return draw(arrays(np.float64, (n, m), elements=finite))


@settings(max_examples=60, deadline=None)
@given(tiny_tables(), st.data())
def test_exact_solvers_equal_brute_force(g, data):
    m = g.shape[1]
    k = data.draw(st.integers(1, m))
    ref = brute.solve(g, arcs=k)
    sol = ring_dp.solve_k(g, k)
    assert sol.objective == pytest.approx(ref.objective, abs=1e-9)
    assert labelling_value(g, sol.labels) == pytest.approx(sol.objective, abs=1e-9)
    assert max(sol.n_switches, 1) <= k
    lam = data.draw(st.floats(0.0, 2.0))
    p = potts.solve(g, lam)
    assert p.objective == pytest.approx(brute.solve(g, penalty=lam).objective, abs=1e-9)
    assert labelling_value(g, p.labels, lam) == pytest.approx(p.objective, abs=1e-9)


@settings(max_examples=40, deadline=None)
@given(moderate_tables(), st.data())
def test_ring_dp_equals_domain_wall_enumeration(g, data):
    m = g.shape[1]
    k = data.draw(st.integers(1, min(m, 5)))
    e = domain_walls.solve(g, k)
    assert e.info["complete"]
    d = ring_dp.solve_k(g, k)
    assert d.objective == pytest.approx(e.objective, abs=1e-9)


@settings(max_examples=40, deadline=None)
@given(moderate_tables(), st.floats(0.0, 1.5))
def test_potts_equals_front_minus_penalty(g, lam):
    m = g.shape[1]
    front = ring_dp.solve_front(g, m)
    # K >= 2 arcs make K switches; one arc makes none
    best = max(s.objective - lam * (k if k >= 2 else 0) for k, s in enumerate(front, start=1))
    assert potts.solve(g, lam).objective == pytest.approx(best, abs=1e-9)


@settings(max_examples=40, deadline=None)
@given(moderate_tables())
def test_greedy_equals_zero_penalty(g):
    assert greedy.solve(g).objective == pytest.approx(potts.solve(g, 0.0).objective, abs=1e-12)
    assert greedy.solve(g).objective == pytest.approx(g.max(0).sum(), abs=1e-12)


def test_front_equals_single_solves():
    rng = np.random.default_rng(3)
    g = rng.normal(size=(30, 24))
    front = ring_dp.solve_front(g, 8)
    for k in range(1, 9):
        assert front[k - 1].objective == pytest.approx(ring_dp.solve_k(g, k).objective, abs=1e-12)
    values = [s.objective for s in front]
    assert all(b >= a - 1e-12 for a, b in zip(values, values[1:], strict=False))  # at most K switches


def test_constraints_forbidden_patterns_and_min_arc():
    rng = np.random.default_rng(4)
    g = rng.normal(size=(4, 6))
    forbid = np.array([True, False, False, False])
    c = Constraints(forbidden_patterns=forbid)
    sol = ring_dp.solve_k(g, 3, c)
    assert 0 not in set(sol.labels)
    assert sol.objective == pytest.approx(brute.solve(g[1:], arcs=3).objective, abs=1e-12)
    assert 0 not in set(potts.solve(g, 0.1, c).labels)
    long = ring_dp.solve_k(g, 3, Constraints(min_arc=2))
    assert all(count >= 2 for _s, count, _p in arcs_of(long.labels))
    # against brute force restricted to arcs of length >= 2
    import itertools

    best = -np.inf
    for lab in itertools.product(range(4), repeat=6):
        arcs = arcs_of(np.array(lab))
        if len(switches_of(np.array(lab))) <= 3 and all(c >= 2 for _s, c, _p in arcs):
            best = max(best, labelling_value(g, np.array(lab)))
    assert long.objective == pytest.approx(best, abs=1e-12)


def test_forbidden_transitions_in_potts():
    rng = np.random.default_rng(5)
    g = rng.normal(size=(3, 6))
    ft = np.zeros((3, 3), bool)
    ft[0, 1] = ft[1, 0] = True
    sol = potts.solve(g, 0.05, Constraints(forbidden_transitions=ft))
    lab = sol.labels
    for j in range(6):
        assert not ft[lab[j - 1], lab[j]]
    import itertools

    best = max(labelling_value(g, np.array(lab), 0.05) for lab in itertools.product(range(3), repeat=6)
               if not any(ft[lab[j - 1], lab[j]] for j in range(6)))
    assert sol.objective == pytest.approx(best, abs=1e-12)


def test_bad_solver_input():
    with pytest.raises(ValueError, match="NaN"):
        ring_dp.solve_k(np.array([[np.nan, 1.0]]), 1)
    with pytest.raises(ValueError):
        ring_dp.solve_k(np.zeros((2, 4)), 5)
    with pytest.raises(ValueError):
        potts.solve(np.zeros((2, 4)), float("nan"))


@settings(max_examples=40, deadline=None)
@given(tiny_tables(), st.data())
def test_exact_k_with_forbidden_transitions_equals_brute_force(g, data):
    import itertools

    n, m = g.shape
    ft = np.array(data.draw(arrays(np.bool_, (n, n))))
    np.fill_diagonal(ft, False)
    k = data.draw(st.integers(1, m))
    cap = 0 if k == 1 else k
    best = -np.inf
    for lab in itertools.product(range(n), repeat=m):
        lab = np.array(lab)
        if len(switches_of(lab)) <= cap and not any(ft[lab[j - 1], lab[j]] for j in range(m)):
            best = max(best, labelling_value(g, lab))
    c = Constraints(forbidden_transitions=ft)
    sol = ring_dp.solve_k(g, k, c)
    assert sol.objective == pytest.approx(best, abs=1e-9)
    lab = sol.labels
    assert not any(ft[lab[j - 1], lab[j]] for j in range(m))


def test_lift_first_unsafe_transitions():
    from contact_planner.core.robot import load_robot
    from contact_planner.solvers.chain_dp import lift_first_unsafe

    robot = load_robot("hexapod")
    bad = lift_first_unsafe(robot.patterns, robot.min_stance)
    common = robot.patterns.astype(int) @ robot.patterns.T.astype(int)
    assert np.array_equal(bad, (common < 3) & ~np.eye(40, dtype=bool))
    assert bad.any() and not bad.all()
