"""Synthetic runs for the identification tests: the probe-like gaits planned on the hexapod and the perturbed
robot ("the truth") whose quasi-static runs the fits must recover."""

from contact_planner.execution import identify as idf
from contact_planner.execution.executed_plan import build_execution
from contact_planner.planning.planner import Planner
from contact_planner.planning.request import PlanRequest

TRUE = {"mu_ratio": 1.8, "leg_length_m": 0.038, "com_offset_m": 0.012}  # the centre of mass 1.2 cm ahead
FRICTION_REACH = {"mu_ratio": 1.8, "leg_length_m": 0.038}  # the truth of the tests that fit only these two


def probe_executions():
    """(the hexapod, [(direction, execution)]) of its 4-switch lateral pair, forward and turn gaits (grid 11),
    3 cycles each at 3 s a cycle."""
    p = Planner("hexapod", grid=11)
    out = []
    for d, pair in (("lateral", True), ("forward", False), ("turn", False)):
        res = p.plan(PlanRequest(direction=d, contact_switches=4, pair=pair))
        out.append((d, build_execution(p.robot, res, cycles=3, cycle_period_s=3.0, switch_duration_s=0.3)))
    return p.robot, out


def truth_robot(robot, true=TRUE):
    """`robot` with the parameters of `true` set (identify.PARAMETERS' setters); static loads, as the hexapod's."""
    assert robot.load_model == "static"  # the hexapod's YAML: static loads, about the centre of mass
    for name, value in true.items():  # the public parameter table's setters
        robot = idf.PARAMETERS[name].set(robot, value)
    return robot
