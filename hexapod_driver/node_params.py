"""Node parameters declared from one table: descriptor, range, read-only, and value checks.

The one parameter mechanism of every node of the project (planner, executor, evaluation, sim_robot and
hexapod_driver's driver_node). `Param(default, kind, description, lo, hi, live)` per name;
`declare(node, table)` declares them all with a `ParameterDescriptor` (description, static type,
`FloatingPointRange` / `IntegerRange`, read_only = not live) and returns their checked values;
`check(name, spec, value)` gives (value, '') or (None, reason); `from_pairs(...)` builds a table of
read-only parameters from (default, description) pairs.

Types are kept: a float parameter stays a double (`ros2 param describe` says double) when given an
integer (`-p trajectory_dt:=1`, `trajectory_dt: 1` in a params file, `ros2 param set ... 1`): the
integer is converted to a double before rclpy applies the descriptor (the overrides at declaration,
a pre-set callback for live sets). Likewise a string list takes one comma-separated string, and a
string parameter with `yaml_true` takes the YAML true a command line makes of it (`up_axis:=y`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.parameter import Parameter

BOOL, INT, FLOAT = ParameterType.PARAMETER_BOOL, ParameterType.PARAMETER_INTEGER, ParameterType.PARAMETER_DOUBLE
STRING, STRINGS = ParameterType.PARAMETER_STRING, ParameterType.PARAMETER_STRING_ARRAY


@dataclass(frozen=True)
class Param:
    default: Any
    kind: int
    description: str
    lo: float | None = None
    hi: float | None = None
    live: bool = True
    choices: tuple[str, ...] = ()
    yaml_true: str = ""  # a string parameter: the text a YAML true stands for ("y" for up_axis:=y)


def descriptor(name: str, spec: Param) -> ParameterDescriptor:
    d = ParameterDescriptor(name=name, type=spec.kind, description=spec.description, read_only=not spec.live)
    if spec.kind == FLOAT and spec.lo is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(spec.lo), to_value=float(spec.hi), step=0.0)]
    elif spec.kind == INT and spec.lo is not None:
        d.integer_range = [IntegerRange(from_value=int(spec.lo), to_value=int(spec.hi), step=1)]
    if spec.choices:
        d.additional_constraints = "one of: " + ", ".join(spec.choices)
    return d


def check(name: str, spec: Param, value: Any) -> tuple[Any, str]:
    """(converted value, '') or (None, reason)."""
    if spec.kind == FLOAT:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return None, f"{name} must be a number, got {value!r}"
        v = float(value)
        if not math.isfinite(v) or (spec.lo is not None and not spec.lo <= v <= spec.hi):
            return None, f"{name} must be in [{spec.lo}, {spec.hi}], got {value!r}"
        return v, ""
    if spec.kind == INT:
        if isinstance(value, bool) or not isinstance(value, int):
            return None, f"{name} must be an integer, got {value!r}"
        if spec.lo is not None and not spec.lo <= value <= spec.hi:
            return None, f"{name} must be in [{spec.lo}, {spec.hi}], got {value!r}"
        return value, ""
    if spec.kind == BOOL:
        return (value, "") if isinstance(value, bool) else (None, f"{name} must be true or false, got {value!r}")
    if spec.kind == STRINGS:
        if isinstance(value, str):
            value = [v.strip() for v in value.split(",") if v.strip()]
        if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
            return None, f"{name} must be a list of strings, got {value!r}"
        return list(value), ""
    if not isinstance(value, str):
        return None, f"{name} must be a string, got {value!r}"
    if spec.choices and value not in spec.choices:
        return None, f"{name} must be one of {', '.join(spec.choices)}, got {value!r}"
    return value, ""


def coerce(param: Parameter, spec: Param) -> Parameter:
    """The parameter in its declared type where the value converts losslessly (an integer for a float, a
    comma-separated string for a string list, a YAML true for a string with `yaml_true`); else unchanged
    (rclpy then refuses the wrong type with its reason)."""
    t, v = param.type_, param.value
    if spec.kind == FLOAT and t == Parameter.Type.INTEGER:
        return Parameter(param.name, Parameter.Type.DOUBLE, float(v))
    if spec.kind == STRINGS and t == Parameter.Type.STRING:
        return Parameter(param.name, Parameter.Type.STRING_ARRAY, [x.strip() for x in v.split(",") if x.strip()])
    if spec.kind == STRINGS and t == Parameter.Type.BYTE_ARRAY and not v:  # `[]` in a params file
        return Parameter(param.name, Parameter.Type.STRING_ARRAY, [])
    if spec.kind == STRING and spec.yaml_true and t == Parameter.Type.BOOL and v is True:
        return Parameter(param.name, Parameter.Type.STRING, spec.yaml_true)
    return param


def from_pairs(entries: dict[str, tuple[Any, str]], live: bool = False, **extra: dict) -> dict[str, Param]:
    """A table from name -> (default, description) pairs, the kind from the default's type (read-only
    unless `live`); `extra` gives keyword arguments of Param per name (ranges, choices, yaml_true)."""
    kinds = {bool: BOOL, int: INT, float: FLOAT, str: STRING, list: STRINGS}
    return {name: Param(default, kinds[type(default)], doc, live=live, **extra.get(name, {}))
            for name, (default, doc) in entries.items()}


def declare(node, table: dict[str, Param]) -> dict[str, Any]:
    """Declare every parameter of `table` on `node` in its type (see the module doc); the checked values
    (ValueError on a bad override). Also installs the pre-set callback that converts live sets."""
    overrides = getattr(node, "_parameter_overrides", None)  # rclpy keeps the command line and params files here
    if isinstance(overrides, dict):
        for name, spec in table.items():
            if name in overrides:
                overrides[name] = coerce(overrides[name], spec)
    node.add_pre_set_parameters_callback(
        lambda params: [coerce(p, table[p.name]) if p.name in table else p for p in params])
    out = {}
    for name, spec in table.items():
        value = node.declare_parameter(name, spec.default, descriptor(name, spec)).value
        v, why = check(name, spec, value)
        if why:
            raise ValueError(f"parameter {why}")
        out[name] = v
    return out
