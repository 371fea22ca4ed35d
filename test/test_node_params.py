"""One parameter mechanism (node_params) for the five nodes: integers accepted for floats, the type kept.

For each installed node: every float parameter given as an integer in a params file, one more on the
command line; the node starts, `describe_parameters` says double for each and the values are floats;
a live `set_parameters` with an integer for a live float keeps the double type (read-only ones are
refused as read-only, never as a type error). Plus the same three routes in-process on node_params.
"""

import math

import pytest
import yaml
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import DescribeParameters, GetParameters, SetParameters
from rclpy.parameter import parameter_value_to_python

from contact_planner.ros.params_file import node_tables
from hexapod_driver import node_params
from hexapod_driver.node_params import FLOAT, STRING, STRINGS, Param

NODE_ARGS = {  # what each node needs to start here (no hardware, no atlas wait)
    "planner_node": {"preload": False, "robots": ["hexapod"]},
    "executor_node": {"preload": False, "robots": ["hexapod"]},
    "driver_node": {"mock": True},
    "evaluation_node": {},
    "sim_robot_node": {},
}


def integer_for(spec: Param) -> int:
    """An integer inside the float parameter's range, next to its default (at least 1: a 0 s timeout or
    limit is a degenerate setting, not what this test is about)."""
    v = max(1, round(spec.default))
    if spec.lo is not None:
        v = min(max(v, math.ceil(spec.lo)), math.floor(spec.hi))
    return int(v)


def floats_with_integers(table: dict[str, Param]) -> dict[str, int]:
    out = {}
    for name, spec in table.items():
        if spec.kind == FLOAT and (spec.lo is None or math.ceil(spec.lo) <= math.floor(spec.hi)):
            out[name] = integer_for(spec)
    return out


@pytest.mark.parametrize("node", sorted(NODE_ARGS))
def test_integers_for_floats_keep_the_double_type_on_every_node(node, ros, start_node, tmp_path):
    table = node_tables()[node]
    ints = floats_with_integers(table)
    assert ints, f"{node} has float parameters"
    cli_name, *file_names = sorted(ints)
    params_file = tmp_path / "params.yaml"
    params_file.write_text(yaml.safe_dump({node: {"ros__parameters": {k: ints[k] for k in file_names}}}))
    start_node(node, {**NODE_ARGS[node], cli_name: ints[cli_name]}, client=ros, service=f"{node}/describe_parameters",
               log_name=f"{node}_int_params", extra_args=["--params-file", str(params_file)])
    names = sorted(ints)
    desc = ros.call(ros.node.create_client(DescribeParameters, f"/{node}/describe_parameters"),
                    DescribeParameters.Request(names=names), timeout=10).descriptors
    assert {d.name: d.type for d in desc} == {n: ParameterType.PARAMETER_DOUBLE for n in names}
    values = ros.call(ros.node.create_client(GetParameters, f"/{node}/get_parameters"),
                      GetParameters.Request(names=names), timeout=10).values
    for n, v in zip(names, values, strict=True):
        got = parameter_value_to_python(v)
        assert type(got) is float and got == ints[n], (n, got)
    # a live set with an integer
    setter = ros.node.create_client(SetParameters, f"/{node}/set_parameters")
    live = [n for n in names if table[n].live]
    name = live[0] if live else names[0]
    msg = ParameterMsg(name=name, value=ParameterValue(type=ParameterType.PARAMETER_INTEGER,
                                                       integer_value=ints[name]))
    res = ros.call(setter, SetParameters.Request(parameters=[msg]), timeout=10).results[0]
    if live:
        assert res.successful, res.reason
    else:
        assert not res.successful and "read-only" in res.reason, res.reason
    desc = ros.call(ros.node.create_client(DescribeParameters, f"/{node}/describe_parameters"),
                    DescribeParameters.Request(names=[name]), timeout=10).descriptors
    assert desc[0].type == ParameterType.PARAMETER_DOUBLE


def test_node_params_routes_in_process(tmp_path):
    import rclpy
    from rclpy.parameter import Parameter

    table = {"rate": Param(2.5, FLOAT, "a float", 0.0, 100.0), "names": Param(["a"], STRINGS, "a list"),
             "up": Param("z", STRING, "an axis", yaml_true="y")}
    f = tmp_path / "p.yaml"
    f.write_text("n:\n  ros__parameters:\n    rate: 7\n    names: b,c\n")
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        for args, want in ((["-p", "rate:=3", "-p", "up:=y"], {"rate": 3.0, "names": ["a"], "up": "y"}),
                           (["--params-file", str(f)], {"rate": 7.0, "names": ["b", "c"], "up": "z"})):
            node = rclpy.create_node("n", context=ctx, cli_args=["--ros-args", *args])
            try:
                got = node_params.declare(node, table)
                assert got == want and type(got["rate"]) is float
                assert node.describe_parameter("rate").type == ParameterType.PARAMETER_DOUBLE
                r = node.set_parameters([Parameter("rate", Parameter.Type.INTEGER, 9)])[0]
                assert r.successful and node.get_parameter("rate").value == 9.0
                assert node.describe_parameter("rate").type == ParameterType.PARAMETER_DOUBLE
                r = node.set_parameters([Parameter("rate", Parameter.Type.INTEGER, 1000)])[0]
                assert not r.successful  # the range still holds
                r = node.set_parameters([Parameter("rate", Parameter.Type.STRING, "fast")])[0]
                assert not r.successful and node.get_parameter("rate").value == 9.0
            finally:
                node.destroy_node()
    finally:
        ctx.try_shutdown()
