"""Drift-constrained planning: exact rotation-in-state DP against brute force, and on the hexapod."""

import itertools

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from contact_planner.core.ring import switches_of
from contact_planner.planning.request import PlanRequest
from contact_planner.solvers import constrained
from contact_planner.solvers.base import labelling_value


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 3), st.integers(2, 6), st.integers(1, 3), st.integers(0, 2**31 - 1))
@example(n=2, m=2, arcs=1, seed=2**31 - 1)  # first segment's shift beyond the bin window: was an IndexError
def test_exact_rotation_dp_equals_brute_force_on_bin_aligned_instances(n, m, arcs, seed):
    rng = np.random.default_rng(seed)
    g = rng.normal(size=(n, m))
    h = rng.integers(-6, 7, size=(n, m)) * 0.25  # multiples of the bin width (bound 1, 4 bins)
    cap = 0 if arcs == 1 else arcs
    best = -np.inf
    for lab in itertools.product(range(n), repeat=m):
        lab = np.array(lab)
        if len(switches_of(lab)) <= cap and abs(h[lab, np.arange(m)].sum()) <= 1.0 + 1e-12:
            best = max(best, labelling_value(g, lab))
    if best == -np.inf:
        with pytest.raises(ValueError):
            constrained.exact_rotation(g, h, 1.0, arcs)
        return
    sol = constrained.exact_rotation(g, h, 1.0, arcs)
    assert sol.objective == pytest.approx(best, abs=1e-9)
    assert abs(sol.info["rotation"]) <= 1.0 + 1e-12 and len(switches_of(sol.labels)) <= cap


def test_lateral_gait_with_bounded_rotation(planner):
    free = planner.plan(PlanRequest(direction="lateral", contact_switches=6)).gait
    assert abs(free.predicted.dtheta_rad) > 0.3
    bounded = planner.plan(PlanRequest(direction="lateral", contact_switches=6, max_rotation=0.05)).gait
    achieved = bounded.notes["drift_constraint"]["achieved"]["rotation_rad"]
    assert abs(achieved) <= 0.05 and abs(bounded.predicted.dtheta_rad) <= 0.05 + 1e-12
    assert bounded.predicted.dy_bl > 0.5 * free.predicted.dy_bl  # still sidewinds
    assert bounded.objective <= free.objective + 1e-12
    # the multiplier search is never better than the exact search when it finds anything
    try:
        lag = planner.plan(PlanRequest(direction="lateral", contact_switches=6, max_rotation=0.05,
                                       constraint_method="lagrangian")).gait
        assert lag.objective <= bounded.objective + 1e-9
    except ValueError as exc:
        assert "no gait within the bounds" in str(exc)  # the duality gap


def test_heading_with_rotation_and_off_axis_bounds(planner):
    g = planner.plan(PlanRequest(direction="30", contact_switches=6, max_rotation=0.1, max_drift=0.03)).gait
    a = g.notes["drift_constraint"]["achieved"]
    assert abs(a["rotation_rad"]) <= 0.1 and abs(a["off_axis_bl"]) <= 0.03
    with pytest.raises(ValueError):
        planner.plan(PlanRequest(direction="turn", contact_switches=4, max_drift=0.01))
    with pytest.raises(ValueError):
        planner.plan(PlanRequest(direction="lateral", contact_switches=4, max_rotation=-1.0))
