"""Node parameters declared from one table: descriptor, range, read-only, and value checks.

`Param(default, kind, description, lo, hi, live)` per name; `declare(node, table)` declares them all
with a `ParameterDescriptor` (description, type, `FloatingPointRange` / `IntegerRange`, read_only =
not live) and returns their checked values; `check(name, spec, value)` gives (value, '') or
(None, reason). Floats are declared with dynamic typing, so an integer (`-p trajectory_dt:=1`) is
accepted and converted; a string list also takes one comma-separated string.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType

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


def descriptor(name: str, spec: Param) -> ParameterDescriptor:
    d = ParameterDescriptor(name=name, type=spec.kind, description=spec.description, read_only=not spec.live)
    if spec.kind in (FLOAT, STRINGS):
        d.dynamic_typing = True  # 50 for a float, "a,b" for a list: converted by check()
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


def declare(node, table: dict[str, Param]) -> dict[str, Any]:
    """Declare every parameter of `table` on `node`; the checked values (ValueError on a bad override)."""
    out = {}
    for name, spec in table.items():
        value = node.declare_parameter(name, spec.default, descriptor(name, spec)).value
        v, why = check(name, spec, value)
        if why:
            raise ValueError(f"parameter {why}")
        out[name] = v
    return out
