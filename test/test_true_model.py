"""True-model planning on the default hexapod: rotation bound on the simulated cycle, direction, stability."""

import numpy as np
import pytest

from contact_planner.core.gait import make_gait
from contact_planner.core.path import ShapePath
from contact_planner.core.robot import load_robot
from contact_planner.model.simulate import simulate_gait
from contact_planner.planning.true_model import TrueModelPlanner


@pytest.fixture(scope="module")
def setup():
    robot = load_robot("hexapod")
    return robot, TrueModelPlanner(robot, steps=4), ShapePath.circle(robot.gait_radius, 48)


@pytest.mark.parametrize("direction", ["lateral", "forward"])
def test_true_plan_meets_the_bound_on_the_simulated_cycle_and_the_direction(setup, direction):
    robot, tp, path = setup
    res = tp.plan(path, direction, 6, max_rotation=0.05)
    assert abs(res.simulated["dtheta_rad"]) <= 0.05
    assert abs(res.direction_error_deg) <= 2.0, res.direction_note
    assert res.along_bl > 0.308  # the fast planner's best simulated value at K = 6 (issue 11)
    # the reported value is the simulator's: simulate_gait of the same gait agrees to 1e-4 BL
    n = len(robot.patterns)
    g = make_gait(robot, direction, "true", res.path, np.zeros((n, 48, 3)), res.labels, res.value_bl,
                  "se2_dp", 0.0)
    sim = simulate_gait(robot, g, cycles=1).info["cycle_single"]
    assert sim.dx_bl == pytest.approx(res.simulated["dx_bl"], abs=1e-4)
    assert sim.dy_bl == pytest.approx(res.simulated["dy_bl"], abs=1e-4)
    assert res.value_bl == pytest.approx(res.along_bl, abs=2e-3)  # table (4 steps) against the refined cycle


def test_heading_request_is_met_within_two_degrees(setup):
    robot, tp, path = setup
    res = tp.plan(path, "30", 6, max_rotation=0.05)
    assert abs(res.direction_error_deg) <= 2.0, res.direction_note
    assert abs(res.travel_heading_deg - 30.0) == pytest.approx(abs(res.direction_error_deg), abs=1e-9)
    assert abs(res.simulated["dtheta_rad"]) <= 0.05
    # a moved start phase is the same closed path: the gait's path and labels simulate to the reported cycle
    from contact_planner.model.path_elements import simulate_labels

    again = simulate_labels(robot, res.path, robot.patterns, res.labels)
    assert again["dx_bl"] == pytest.approx(res.simulated["dx_bl"], abs=1e-12)
    assert np.abs(res.path.shapes(np.linspace(0, 6, 7))).max() <= path.radius + 1e-9


def test_shifted_path_is_the_same_curve_started_later():
    from contact_planner.planning.true_model import shifted_path

    p = ShapePath.ellipse(0.9, 0.5, 24, centre=(0.1, -0.2), rotation=0.3)
    q = shifted_path(p, 5)
    tau = np.linspace(0, 2 * np.pi, 31)
    assert np.abs(q.shapes(tau) - p.shapes(tau + 2 * np.pi * 5 / 24)).max() < 1e-12
    assert np.abs(q.velocity(tau) - p.velocity(tau + 2 * np.pi * 5 / 24)).max() < 1e-12


def test_stable_constraint_gives_a_statically_stable_cycle(setup):
    _, tp, path = setup
    res = tp.plan(path, "lateral", 6, max_rotation=0.05, stable=0.0)
    assert res.stability["stable_fraction"] == 1.0 and res.stability["min_margin_m"] >= 0.0
    free = tp.plan(path, "lateral", 6, max_rotation=0.05)
    assert free.stability["min_margin_m"] < 0  # the unconstrained optimum does rely on unstable stances


def test_bad_requests_are_refused(setup):
    _, tp, path = setup
    with pytest.raises(ValueError, match="one contact switch"):
        tp.plan(path, "lateral", 1)
    with pytest.raises(ValueError, match="max_rotation"):
        tp.plan(path, "lateral", 4, max_rotation=-0.1)
    with pytest.raises(ValueError, match="direction"):
        tp.plan(path, "sideways", 4)
