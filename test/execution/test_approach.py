"""The driver's approach to a trajectory's first point, seen by the simulated robot (no ROS, no bus).

The approach happens before STARTED, so the evaluation leaves it out, but the robot moves: the straight
joint-space move bends the body while the first pattern's legs are already lifted (they leave the stance
tolerance within the first few percent of the move). The staged approach bends the body with every foot
down; its effect depends on the body move only, not on the gait.
"""

import numpy as np
import pytest

from contact_planner.execution.executed_plan import build_execution
from contact_planner.execution.sim_robot import SimRobot
from contact_planner.planning.request import PlanRequest
from hexapod_driver.config import load_driver_config
from hexapod_driver.motion import plan_approach

CONTROL_DT = 0.02  # the driver's 50 Hz reference


def approach_pose(planner, first: np.ndarray, names: list[str], mode: str) -> np.ndarray:
    """Pose (x, y in m, theta in rad) of the simulated robot after the approach from rest (all joints 0)."""
    cfg = load_driver_config("hexapod")
    assert names == cfg.names
    a = plan_approach(np.zeros(len(names)), first, 0.5, cfg.stance(), mode)
    t = np.arange(0.0, a.duration_s + CONTROL_DT, CONTROL_DT)
    sim = SimRobot(planner.robot)
    sim.advance([(float(tk), names, list(a.at(tk))) for tk in t])
    return sim.pose


@pytest.mark.parametrize("direction", ["lateral", "forward"])
def test_staged_approach_turns_the_robot_less_than_the_direct_one(planner, direction):
    res = planner.plan(PlanRequest(robot="hexapod", direction=direction, contact_switches=6))
    tr = build_execution(planner.robot, res).trajectory
    names, first = list(tr.joint_names), np.asarray(tr.positions[0])
    direct = approach_pose(planner, first, names, "direct")
    staged = approach_pose(planner, first, names, "staged")
    # measured (grid 11): direct 0.25 rad lateral, -0.34 rad forward; staged -0.19 rad for both
    assert abs(staged[2]) < 0.8 * abs(direct[2])
    assert abs(direct[2]) > 0.1  # the effect this guards against is there with the direct approach
