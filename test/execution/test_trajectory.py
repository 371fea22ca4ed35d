"""Gait -> joint trajectory: limits, stance counts through switches, seam continuity, names."""

import numpy as np
import pytest

from contact_planner.core.robot import joint_specs
from contact_planner.execution.trajectory import gait_trajectory
from contact_planner.planning.planner import Planner
from contact_planner.planning.request import PlanRequest


@pytest.mark.parametrize("direction,k", [("lateral", 6), ("forward", 4), ("turn", 2), ("forward", 0)])
def test_trajectory_properties(planner, direction, k):
    robot = planner.robot
    gait = planner.plan(PlanRequest(direction=direction, contact_switches=k)).gait
    tr = gait_trajectory(robot, gait, cycle_period_s=3.0, switch_duration_s=0.5, dt=0.01, cycles=2)
    assert tr.joint_names == [j.name for j in robot.joints]
    assert np.all(np.diff(tr.times) > 0)
    lo = np.radians([j.min_deg for j in robot.joints])
    hi = np.radians([j.max_deg for j in robot.joints])
    assert np.all(tr.positions >= lo - 1e-12) and np.all(tr.positions <= hi + 1e-12)
    assert tr.legs_down.sum(1).min() >= robot.min_stance
    # ends where it starts: the cycle seam is continuous
    assert np.abs(tr.positions[-1] - tr.positions[0]).max() < 1e-12
    steps = np.abs(np.diff(tr.positions, axis=0)).max()
    assert steps < np.radians(8)  # no jumps between set-points
    switches = len(gait.switch_indices)
    assert tr.cycle_time_s == pytest.approx(3.0 + 0.5 * (switches if switches >= 2 else 0))


def test_switch_lands_before_it_lifts(planner):
    robot = planner.robot
    gait = planner.plan(PlanRequest(direction="lateral", contact_switches=6)).gait
    tr = gait_trajectory(robot, gait, switch_duration_s=0.4, dt=0.02)
    legs = list(robot.leg_names)
    cols = [tr.joint_names.index(f"leg_{n}") for n in legs]
    stance = np.radians([j.stance_deg for j in robot.joints if j.kind == "leg"])
    at_stance = np.isclose(tr.positions[:, cols], stance, atol=1e-9)
    # legs reported down are at their stance angle
    assert np.all(at_stance[tr.legs_down])


@pytest.mark.parametrize("k", [2, 4, 6])
def test_new_legs_land_before_old_legs_lift(planner, k):
    # judged from the joint positions alone (not the trajectory's own legs_down flags): at every set-point
    # at least as many legs are at their stance angle as the smallest stance of the gait has
    robot = planner.robot
    gait = planner.plan(PlanRequest(direction="lateral", contact_switches=k)).gait
    tr = gait_trajectory(robot, gait, switch_duration_s=0.4, dt=0.02, cycles=2)
    cols = [tr.joint_names.index(f"leg_{n}") for n in robot.leg_names]
    stance = np.radians([j.stance_deg for j in robot.joints if j.kind == "leg"])
    at = np.isclose(tr.positions[:, cols], stance, atol=1e-9)  # (T, legs)
    table = gait.stance()
    smallest = min(int(table[j].sum()) for j in range(gait.samples))
    assert at.sum(1).min() >= smallest >= robot.min_stance
    changes = np.flatnonzero(np.any(at[1:] != at[:-1], axis=1)) + 1
    lifts = 0
    for t in changes:
        landed, lifted = at[t] & ~at[t - 1], at[t - 1] & ~at[t]
        assert not (landed.any() and lifted.any())  # never in the same step
        lifts += bool(lifted.any())
    assert 0 < lifts <= 2 * len(gait.switch_indices)  # at most one lift per switch and cycle


def test_centipede_gets_default_joint_names():
    p = Planner("centipede", grid=5)
    names = [s.name for s in joint_specs(p.robot)]
    assert names[:5] == [f"body_joint_{k}" for k in range(1, 6)] and "leg_L6" in names
    tr = gait_trajectory(p.robot, p.plan(PlanRequest(direction="lateral", contact_switches=4)).gait)
    assert tr.positions.shape[1] == 17


def test_bad_trajectory_parameters(planner):
    gait = planner.plan(PlanRequest(direction="lateral", contact_switches=2)).gait
    with pytest.raises(ValueError):
        gait_trajectory(planner.robot, gait, cycle_period_s=0)
    with pytest.raises(ValueError):
        gait_trajectory(planner.robot, gait, dt=float("nan"))
