"""The public API (contact_planner/__init__.py): load a robot, build a request, plan, simulate."""

import numpy as np

import contact_planner as cp


def test_a_notebook_user_plans_and_simulates_a_small_gait():
    robot = cp.load_robot("hexapod")
    assert isinstance(robot, cp.RobotModel)
    request = cp.PlanRequest(direction="forward", contact_switches=2)
    result = cp.Planner(robot, grid=11).plan(request)
    assert isinstance(result, cp.PlanResult) and isinstance(result.gait, cp.Gait)
    assert 0 < len(result.gait.switch_indices) <= 2
    sim = cp.simulate_gait(robot, result.sequence)
    assert isinstance(sim, cp.SimResult) and isinstance(sim.per_cycle, cp.Displacement)
    assert sim.per_cycle.dx_bl > 0.0  # a forward gait walks forward in the full simulation too
    again = cp.plan("hexapod", grid=11, direction="forward", contact_switches=2)
    np.testing.assert_array_equal(again.gait.labels, result.gait.labels)


def test_bad_requests_raise_the_api_error():
    try:
        cp.PlanRequest(direction="forward", contact_switches=-1)
    except cp.PlanningError as exc:
        assert "contact_switches" in str(exc)
    else:
        raise AssertionError("a negative number of switches was accepted")


def test_every_public_name_is_there():
    for name in cp.__all__:
        assert getattr(cp, name) is not None, name
