"""config/params.yaml: every node's parameters at their defaults, as the nodes declare them, loadable."""

from pathlib import Path

import yaml

PARAMS_FILE = Path(__file__).resolve().parent.parent / "config" / "params.yaml"


def _tables():
    from contact_planner.ros.params_file import node_tables

    return {node: {k: p.default for k, p in tab.items()} for node, tab in node_tables().items()}


def test_params_file_holds_every_parameter_at_its_default():
    data = yaml.safe_load(PARAMS_FILE.read_text())
    assert set(data) == {"planner_node", "driver_node", "evaluation_node", "sim_robot_node", "executor_node"}
    for node, table in _tables().items():
        got = data[node]["ros__parameters"]
        assert got == table, node
        for k, v in table.items():  # same types too (a float default written as 1 would declare an integer)
            assert type(got[k]) is type(v), (node, k)


def test_params_file_marks_exactly_the_read_only_parameters():
    from contact_planner.ros.params_file import node_tables, params_yaml

    text = PARAMS_FILE.read_text()
    assert text == params_yaml(node_tables())  # regenerate: python -m contact_planner.ros.params_file
    tables = node_tables()
    for node, tab in tables.items():  # each parameter's line, in its node's section, marked iff read-only
        section = text.split(f"{node}:\n", 1)[1].split("\n", len(tab) + 1)[1:len(tab) + 1]
        for line, (name, p) in zip(section, tab.items(), strict=True):
            assert line.strip().startswith(f"{name}:") and line.endswith("[read-only]") == (not p.live), line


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
