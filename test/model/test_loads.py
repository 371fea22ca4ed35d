"""Static load model: balance of force and moment, tipping, stability margin and the stable constraint."""

import numpy as np
import pytest

from contact_planner.core.path import ShapePath
from contact_planner.core.robot import load_robot
from contact_planner.model import loads
from contact_planner.model.kinematics import foot_kinematics


@pytest.fixture(scope="module")
def robot():
    return load_robot("hexapod")


def pattern(robot, names):
    row = np.array([n in names for n in robot.leg_names])
    return int(np.flatnonzero((robot.patterns == row).all(1))[0])


@pytest.mark.parametrize("seed", range(5))
def test_loads_sum_to_the_weight_and_balance_the_moment(robot, seed):
    rng = np.random.default_rng(seed)
    r = rng.uniform(-1.2, 1.2, size=(50, 2))
    pos = foot_kinematics(robot, r).pos
    stance = robot.patterns[rng.integers(len(robot.patterns), size=50)]
    w = loads.static_loads(pos, stance)
    assert np.abs(w.sum(-1) - 1).max() < 1e-9
    assert np.abs((w[..., None] * pos).sum(-2)).max() < 1e-9  # moment about the CoM (origin)
    assert np.all(w[~stance] == 0)
    three = stance.sum(-1) == 3  # exact for three feet: the unique solution of the balance
    for i in np.flatnonzero(three)[:5]:
        a = np.vstack([np.ones(3), pos[i][stance[i]].T])
        assert np.allclose(w[i][stance[i]], np.linalg.solve(a, [1.0, 0.0, 0.0]), atol=1e-9)


def test_tripod_bears_positive_loads_and_has_a_positive_margin(robot):
    i = pattern(robot, ["L1", "R2", "L3"])
    pos = foot_kinematics(robot, np.zeros(2)).pos
    w = loads.static_loads(pos, robot.patterns[i])
    assert (w[robot.patterns[i]] > 0).all()
    m = loads.stability_margin(pos, robot.patterns[i])
    # straight body: feet (0.1, .03), (0, -.03), (-0.1, .03); nearest edge L1-R2 at 0.003 / hypot(0.1, 0.06)
    assert m == pytest.approx(0.003 / np.hypot(0.1, 0.06), rel=1e-9)


def test_three_feet_with_the_com_outside_tip_and_are_rejected_under_stable(robot):
    i = pattern(robot, ["L1", "R1", "L2"])  # front pair and middle left: the CoM lies outside the triangle
    pos = foot_kinematics(robot, np.zeros(2)).pos
    w = loads.static_loads(pos, robot.patterns[i])
    assert w.min() < 0  # the right middle corner is missing: R1 would have to pull
    assert loads.stability_margin(pos, robot.patterns[i]) < 0
    path = ShapePath.circle(0.2, 12)  # small shape changes keep the CoM outside
    mask = loads.stable_mask(robot, path, 0.0)
    assert not mask[i].any()
    assert mask[pattern(robot, ["L1", "R2", "L3"])].all()
    all_six = pattern(robot, list(robot.leg_names))
    assert mask[all_six].all()
    assert loads.segment_margins(robot, path)[all_six].min() > 0.02


def test_static_load_shares_feed_the_simulator(robot):
    from contact_planner.model.simulate import body_velocity_batch

    r = np.array([[0.4, -0.3]] * 2)
    rdot = np.array([[1.0, 0.5]] * 2)
    four = np.array([robot.patterns[pattern(robot, ["L1", "R1", "L3", "R2"])]] * 2)
    a = body_velocity_batch(robot, r, rdot, four, loads="equal")
    b = body_velocity_batch(robot, r, rdot, four, loads="static")
    assert np.abs(a - b).max() > 1e-4  # the load distribution changes the Coulomb balance
    with pytest.raises(ValueError, match="load model"):
        body_velocity_batch(robot, r, rdot, four, loads="heavy")


def test_static_loads_and_the_margin_are_taken_about_the_robot_centre_of_mass(robot):
    """body.com_offset_m moves the point the static loads balance the weight about, and the stability margin's:
    a CoM 2 cm ahead loads the front feet more, and a stance the origin keeps inside tips about it."""
    from dataclasses import replace

    ahead = replace(robot, com_offset_m=0.02)
    assert np.allclose(loads.centre_of_mass(ahead), [0.02, 0.0])
    pos = foot_kinematics(robot, np.array([0.3, -0.2])).pos
    six = np.ones(len(robot.legs), bool)
    w0 = loads.load_shares(robot, pos, six, "static")
    w = loads.load_shares(ahead, pos, six, "static")
    assert np.allclose((w[:, None] * pos).sum(0), [0.02, 0.0], atol=1e-9)  # the moment about the CoM balances
    front = [robot.leg_names.index(n) for n in ("L1", "R1")]
    assert w[front].sum() > w0[front].sum() + 0.05
    assert np.allclose(loads.load_shares(ahead, pos, six, "equal"), 1 / 6)  # equal shares do not see it
    i = pattern(robot, ["L1", "R2", "L3"])  # the tripod, straight body: edges L1-R2 and R2-L3 about the CoM
    straight = np.zeros((1, 2))
    m0 = float(loads.pattern_margins(robot, straight)[i, 0])
    toward = 0.02 * 0.06 / np.hypot(0.1, 0.06)  # 2 cm along x brings the CoM this close to both edges
    for c in (0.02, -0.02):
        assert loads.pattern_margins(replace(robot, com_offset_m=c), straight)[i, 0] == pytest.approx(m0 - toward)
    assert loads.pattern_margins(replace(robot, com_offset_m=0.06), straight)[i, 0] < 0 < m0  # tips about it
    r = ShapePath.circle(0.2, 12)
    assert loads.gait_stability(robot, r, robot.patterns[[i] * 12])["min_margin_m"] > \
        loads.gait_stability(replace(robot, com_offset_m=0.06), r, robot.patterns[[i] * 12])["min_margin_m"]
