"""The params file of the project's five nodes: `python -m contact_planner.ros.params_file > config/params.yaml`.

Every node's parameter table (hexapod_driver.node_params.Param) with its defaults, descriptions and
[read-only] marks; test/test_params_file.py keeps config/params.yaml equal to it.
"""

from __future__ import annotations

from typing import Any

from contact_planner.ros.evaluation_node import PARAMS as EVALUATION
from contact_planner.ros.executor_node import PARAMS as EXECUTOR
from contact_planner.ros.planner_node import PARAMS as PLANNER
from contact_planner.ros.sim_robot_node import PARAMS as SIM_ROBOT
from hexapod_driver.driver_node import PARAMS as DRIVER
from hexapod_driver.node_params import Param

PARAMS_FILE_HEADER = """\
# Every node's parameters with their defaults, for `--ros-args --params-file config/params.yaml`
# (ros2 launch: parameters=[...]). Descriptions and ranges: `ros2 param describe <node> <name>`, or the
# PARAMS tables (node_params.Param) in each node's module; test/test_params_file.py keeps this file equal
# to them (`python -m contact_planner.ros.params_file > config/params.yaml` writes it).
# [read-only]: set at start-up only (command line, params file); the others can also change on a running
# node (`ros2 param set`). Integers are accepted for the float parameters everywhere (the type stays double).
"""


def _yaml_value(v: Any) -> str:
    import yaml

    return yaml.safe_dump(v, default_flow_style=True, width=10**6).strip().removesuffix("\n...").strip()


def params_yaml(nodes: dict[str, dict[str, Param]]) -> str:
    """The params file of the given node tables: defaults, descriptions, and [read-only] marks."""
    lines = [PARAMS_FILE_HEADER.rstrip("\n")]
    for node, tab in nodes.items():
        lines += [f"{node}:", "  ros__parameters:"]
        for name, spec in tab.items():
            mark = "" if spec.live else " [read-only]"
            lines.append(f"    {name}: {_yaml_value(spec.default)}  # {spec.description}{mark}")
    return "\n".join(lines) + "\n"


def node_tables() -> dict[str, dict[str, Param]]:
    """The parameter tables of the project's five nodes."""
    return {"planner_node": PLANNER, "driver_node": DRIVER, "evaluation_node": EVALUATION,
            "sim_robot_node": SIM_ROBOT, "executor_node": EXECUTOR}


if __name__ == "__main__":
    print(params_yaml(node_tables()), end="")
