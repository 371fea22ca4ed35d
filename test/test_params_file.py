"""config/params.yaml: every node's parameters at their defaults, as the nodes declare them, loadable."""

from pathlib import Path

import yaml

PARAMS_FILE = Path(__file__).resolve().parent.parent / "config" / "params.yaml"


def _tables():
    from contact_planner.evaluation_node import PARAMETERS as EV
    from contact_planner.executor_node import PARAMS as EX
    from contact_planner.planner_node import PARAMS as PL
    from contact_planner.sim_robot_node import PARAMETERS as SR
    from hexapod_driver.driver_node import PARAMS as DR

    return {"planner_node": {k: p.default for k, p in PL.items()},
            "driver_node": {k: p.default for k, p in DR.items()},
            "executor_node": {k: p.default for k, p in EX.items()},
            "evaluation_node": {k: v[0] for k, v in EV.items()},
            "sim_robot_node": {k: v[0] for k, v in SR.items()}}


def test_params_file_holds_every_parameter_at_its_default():
    data = yaml.safe_load(PARAMS_FILE.read_text())
    for node, table in _tables().items():
        got = data[node]["ros__parameters"]
        assert got == table, node
        for k, v in table.items():  # same types too (a float default written as 1 would declare an integer)
            assert type(got[k]) is type(v), (node, k)


def test_planner_node_starts_from_the_params_file(ros, start_node):
    from rcl_interfaces.srv import GetParameters

    proc = start_node("planner_node", {}, client=ros, service="params_file/plan_gait", log_name="planner_params_file",
                      extra_args=["--params-file", str(PARAMS_FILE), "-r",
                                  "plan_gait:=params_file/plan_gait", "-p", "preload:=false"])
    want = yaml.safe_load(PARAMS_FILE.read_text())["planner_node"]["ros__parameters"]
    names = [k for k in want if k != "preload"]
    client = ros.node.create_client(GetParameters, "/planner_node/get_parameters")
    values = ros.call(client, GetParameters.Request(names=names), timeout=10).values
    from rclpy.parameter import parameter_value_to_python

    got = {n: parameter_value_to_python(v) for n, v in zip(names, values, strict=True)}
    assert {k: list(v) if isinstance(v, (list, tuple)) else v for k, v in got.items()} == \
        {k: want[k] for k in names}
    assert proc.alive()
