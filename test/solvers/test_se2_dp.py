"""True-model DP: brute force on small instances (heading in the state), agreement with the simulator."""

import itertools

import numpy as np
import pytest

from contact_planner.core import se2
from contact_planner.core.gait import make_gait
from contact_planner.core.path import SampledPath, ShapePath
from contact_planner.core.ring import switches_of
from contact_planner.core.robot import load_robot
from contact_planner.model import path_elements
from contact_planner.model.simulate import simulate_gait
from contact_planner.solvers import se2_dp


def brute(t, c, kmax, bound=None, allowed=None):
    n, m, _ = t.shape
    best = {k: -np.inf for k in range(kmax + 1)}
    for lab in itertools.product(range(n), repeat=m):
        lab = np.array(lab)
        if allowed is not None and not allowed[lab, np.arange(m)].all():
            continue
        k = len(switches_of(lab))
        if k > kmax:
            continue
        end = se2.compose_labels(t, lab)
        if bound is not None and abs(end[2]) > bound:
            continue
        v = float(end[:2] @ c)
        for kk in range(k, kmax + 1):
            best[kk] = max(best[kk], v)
    best[1] = best[0]
    return best


def random_table(rng, n, m, grid=None):
    t = rng.normal(size=(n, m, 3)) * np.array([0.02, 0.02, 0.15])
    if grid is not None:
        t[..., 2] = np.round(t[..., 2] / grid) * grid  # headings on the bin grid: bins are exact
    return t


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("bound", [None, 0.12])
def test_dp_equals_brute_force_when_headings_sit_on_the_bins(seed, bound):
    rng = np.random.default_rng(seed)
    n, m, kmax = 3, 7, 3
    t = random_table(rng, n, m, grid=0.01)
    c = np.array([np.cos(0.3 * seed), np.sin(0.3 * seed)])
    ref = brute(t, c, kmax, bound)
    front = se2_dp.solve_front(t, c, kmax, bound=bound, bin_width=0.01)
    for e in front:
        assert e.value == pytest.approx(ref[e.switches], abs=1e-12), (e.switches, e.value, ref)
        if e.labels is not None:  # the value is the returned labels' own composed displacement
            assert len(switches_of(e.labels)) <= e.switches
            end = se2.compose_labels(t, e.labels)
            assert float(end[:2] @ c) == pytest.approx(e.value, abs=1e-12)
            assert bound is None or abs(end[2]) <= bound + 1e-12


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("few_starts", [0, 3, 5])
def test_exact_closure_equals_brute_force_with_many_starts(seed, few_starts):
    """The fast exact closure (label passes and a bound on the start patterns; start sets halved, or one
    pass per live start when at most few_starts are live) reaches the brute-force optimum."""
    rng = np.random.default_rng(300 + seed)
    n, m, kmax = 5, 6, 3
    t = random_table(rng, n, m, grid=0.01)
    c = np.array([np.cos(0.7 * seed), np.sin(0.7 * seed)])
    ref = brute(t, c, kmax, 0.12)
    t_, a, b, ok = se2_dp.prepare(t, c, None)
    front = se2_dp.front_exact(t_, a, b, ok, kmax, 0.12, 0.01, np.arange(n), c, few_starts=few_starts)
    for k in range(kmax + 1):
        best = max(e.value for e in front[: k + 1])
        assert best == pytest.approx(ref[k], abs=1e-12), (k, best, ref)


@pytest.mark.parametrize("seed", range(6))
def test_exact_closure_at_one_switch_count_is_exact_there(seed):
    """exact_at=[kmax] (what a per-cycle solve asks for): that entry is the brute-force optimum, the others
    are feasible and at least the label closure's."""
    rng = np.random.default_rng(700 + seed)
    t = random_table(rng, 5, 6, grid=0.01)
    c = np.array([np.cos(0.5 * seed), np.sin(0.5 * seed)])
    ref = brute(t, c, 3, 0.12)
    one = se2_dp.solve_front(t, c, 3, bound=0.12, bin_width=0.01, exact_at=[3])
    lab = se2_dp.solve_front(t, c, 3, bound=0.12, bin_width=0.01, closure="label")
    assert one[3].value == pytest.approx(ref[3], abs=1e-12)
    for e, e_l in zip(one, lab, strict=True):
        assert e_l.value - 1e-12 <= e.value <= ref[e.switches] + 1e-12


def test_label_closure_misses_what_the_exact_closure_finds():
    """An instance where the label closure is beaten: the exact mode is not the label mode renamed."""
    worse = 0
    for seed in range(30):
        rng = np.random.default_rng(500 + seed)
        t = random_table(rng, 5, 6, grid=0.01)
        c = np.array([0.0, 1.0])
        lab = se2_dp.solve_front(t, c, 3, bound=0.12, bin_width=0.01, closure="label")
        ex = se2_dp.solve_front(t, c, 3, bound=0.12, bin_width=0.01, closure="exact")
        states = se2_dp.solve_front(t, c, 3, bound=0.12, bin_width=0.01, closure="states")
        for e_l, e_x, e_s in zip(lab, ex, states, strict=True):
            assert e_x.value == pytest.approx(e_s.value, abs=1e-12)
            worse += e_l.value < e_x.value - 1e-9
    assert worse > 0


def test_exact_closure_cut_short_reports_the_gap():
    """Stopped after the first pass, the exact closure says how much a wrapping labelling could still add."""
    for seed in range(30):
        rng = np.random.default_rng(500 + seed)
        t = random_table(rng, 5, 6, grid=0.01)
        c = np.array([0.0, 1.0])
        t_, a, b, ok = se2_dp.prepare(t, c, None)
        full = se2_dp.front_exact(t_, a, b, ok, 3, 0.12, 0.01, np.arange(5), c)
        cut = se2_dp.front_exact(t_, a, b, ok, 3, 0.12, 0.01, np.arange(5), c, max_passes=1)
        assert full[0].info["closure_gap"] == 0.0
        fa, ca = se2_dp.at_most(full), se2_dp.at_most(cut)
        with np.errstate(invalid="ignore"):
            missed = float(np.max(np.where(np.isfinite(fa), fa - ca, 0.0)))
        assert cut[0].info["closure_gap"] >= missed - 1e-12
        if missed > 1e-9:
            return
    pytest.fail("no instance where the first pass misses")


@pytest.mark.parametrize("seed", range(4))
def test_heading_state_matters_and_fine_bins_find_the_optimum(seed):
    """Continuous headings: with fine bins the DP reaches the brute-force optimum; the value ignoring
    the heading (sum of segment displacements) would pick differently."""
    rng = np.random.default_rng(100 + seed)
    n, m, kmax = 3, 6, 3
    t = random_table(rng, n, m)
    t[..., 2] *= 4  # strong rotation coupling
    c = np.array([0.0, 1.0])
    ref = brute(t, c, kmax, bound=0.3)
    front = se2_dp.solve_front(t, c, kmax, bound=0.3, bin_width=1e-4)
    for e in front:
        assert e.value == pytest.approx(ref[e.switches], abs=1e-9)


def test_closure_label_mode_is_feasible_and_bounded():
    rng = np.random.default_rng(7)
    t = random_table(rng, 4, 7, grid=0.01)
    c = np.array([1.0, 0.0])
    ref = brute(t, c, 3, 0.12)
    for e in se2_dp.solve_front(t, c, 3, bound=0.12, bin_width=0.01, closure="label"):
        assert e.value <= ref[e.switches] + 1e-12
        if e.labels is not None:
            assert len(switches_of(e.labels)) <= e.switches
            assert e.info["closure_free_bound"] >= ref[e.switches] - 1e-12


@pytest.mark.parametrize("seed", range(4))
def test_hybrid_closure_lies_between_label_and_the_optimum(seed):
    rng = np.random.default_rng(20 + seed)
    t = random_table(rng, 4, 7, grid=0.01)
    c = np.array([0.0, 1.0])
    ref = brute(t, c, 3, 0.12)
    lab = se2_dp.solve_front(t, c, 3, bound=0.12, bin_width=0.01, closure="label")
    hyb = se2_dp.solve_front(t, c, 3, bound=0.12, bin_width=0.01, closure="hybrid")
    for e_l, e_h in zip(lab, hyb, strict=True):
        assert e_l.value - 1e-12 <= e_h.value <= ref[e_h.switches] + 1e-12


def test_stability_mask_is_honoured():
    rng = np.random.default_rng(3)
    t = random_table(rng, 3, 6, grid=0.01)
    allowed = rng.random((3, 6)) > 0.3
    allowed[0] = True  # one pattern always allowed
    c = np.array([0.0, 1.0])
    ref = brute(t, c, 3, None, allowed)
    for e in se2_dp.solve_front(t, c, 3, bin_width=0.01, allowed=allowed):
        assert e.value == pytest.approx(ref[e.switches], abs=1e-12)
        if e.labels is not None:
            assert allowed[e.labels, np.arange(6)].all()


def test_bad_input_is_refused():
    t = np.zeros((2, 5, 3))
    with pytest.raises(ValueError, match="direction"):
        se2_dp.solve_front(t, np.zeros(2), 2)
    with pytest.raises(ValueError, match="segment table"):
        se2_dp.solve_front(np.zeros((2, 5)), np.ones(2), 2)
    with pytest.raises(ValueError, match="rotation bound"):
        se2_dp.solve_front(t, np.ones(2), 2, bound=-1.0)
    with pytest.raises(ValueError, match="switches"):
        se2_dp.solve_front(t, np.ones(2), 9)


def test_sampled_path_is_the_circle_it_samples():
    circle = ShapePath.circle(1.0, 12)
    sp = SampledPath(circle.shapes())
    tau = np.linspace(0, 2 * np.pi, 37)
    assert np.abs(sp.shapes(tau) - circle.shapes(tau)).max() < 1e-12
    assert np.abs(sp.velocity(tau) - circle.velocity(tau)).max() < 1e-12


@pytest.fixture(scope="module")
def hexapod_table():
    robot = load_robot("hexapod")
    path = ShapePath.circle(robot.gait_radius, 24)
    return robot, path, path_elements.segment_table(robot, path, steps=4)


@pytest.mark.parametrize("direction", [(0.0, 1.0), (1.0, 0.0)])
def test_dp_value_equals_the_simulated_cycle(hexapod_table, direction):
    robot, path, table = hexapod_table
    c = np.array(direction)
    e = se2_dp.solve_front(table, c, 4, bound=0.05, closure="label")[4]
    n = len(robot.patterns)
    g = make_gait(robot, "lateral", "true", path, np.zeros((n, path.samples, 3)), e.labels, e.value,
                  "se2_dp", 0.0)
    sim = simulate_gait(robot, g, cycles=1, steps_per_segment=4).info["cycle_single"]
    got = np.array([sim.dx_bl, sim.dy_bl]) @ c
    assert got == pytest.approx(e.value / robot.body_length, abs=1e-9)
    assert abs(sim.dtheta_rad) <= 0.05 + 1e-9
    assert e.value / robot.body_length > 0.1  # it does travel
