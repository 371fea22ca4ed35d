"""contact_planner: gaits for multi-legged robots planned from the geometry of contact.

The public API (a notebook's or a script's entry; the layers under it: docs/architecture.md):

    import contact_planner as cp

    robot = cp.load_robot("hexapod")                        # a package robot name or a robot YAML path
    request = cp.PlanRequest(direction="forward", contact_switches=4)
    result = cp.Planner(robot).plan(request)                # PlanResult: result.gait, result.sequence
    sim = cp.simulate_gait(robot, result.sequence)          # SimResult: sim.per_cycle (BL, BL, rad)

`plan(robot, **fields)` does the middle two lines at once (`grid=`: the atlas's points per axis).
"""

from __future__ import annotations

from typing import Any

from contact_planner.core.displacement import Displacement
from contact_planner.core.gait import Gait
from contact_planner.core.robot import RobotModel, load_robot
from contact_planner.model.simulate import SimResult, simulate_gait
from contact_planner.planning.planner import Planner
from contact_planner.planning.request import PlanningError, PlanRequest
from contact_planner.planning.result import PlanResult

__all__ = ["Displacement", "Gait", "PlanRequest", "PlanResult", "Planner", "PlanningError", "RobotModel",
           "SimResult", "load_robot", "plan", "simulate_gait"]


def plan(robot: RobotModel | str, grid: int | None = None, **fields: Any) -> PlanResult:
    """Plan one request for a robot (a RobotModel, a robot name or a YAML path): PlanRequest(**fields)
    planned by a Planner of the robot, its atlas (`grid` points per axis; None: the robot's default)
    built, or loaded from the cache, first."""
    return Planner(robot, grid=grid).plan(PlanRequest(**fields))
