"""The driver's own configuration: the `joints` section of a robot YAML and nothing else.

Servo map, calibration and limits per joint. The planning sections (body,
shape, friction, contacts, gait) are not read, so a robot file whose planning
keys are wrong still drives its servos. Per joint (degrees, as in the YAML):
`name`, `servo_id`, `zero_offset_deg` (0), `direction` (1 | -1), `min_deg`,
`max_deg`, and optionally `max_speed_deg_s` and `max_accel_deg_s2` (AX-12A
defaults below). Of the planner's keys only `kind` and, for `kind: leg`,
`stance_deg` (the foot-down angle, within the limits) are read: the staged
approach puts every foot down before the body joints move. Other keys (leg,
swing_deg, shape_index, ...) belong to the planner.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hexapod_driver.robot_file import (
    RobotConfigError,
    read_yaml,
    resolve_robot_path,  # file access only
)

from .ax12 import JointCalibration

# AX-12A: no-load speed 59 rpm at 12 V (354 deg/s); the acceleration bound is the driver's own
# choice (a leg reaches full speed within 60 ms), used to ramp commands and stops.
DEFAULT_MAX_SPEED_DEG_S = 354.0
DEFAULT_MAX_ACCEL_DEG_S2 = 6000.0


class DriverConfigError(ValueError):
    """A `joints` section the driver cannot use; the message names the file and the key."""


@dataclass(frozen=True)
class DriverConfig:
    """Joint calibrations in bus order, with per-joint speed (rad/s) and acceleration (rad/s^2) limits."""

    joints: tuple[JointCalibration, ...]
    max_speed: np.ndarray  # (J,) rad/s
    max_accel: np.ndarray  # (J,) rad/s^2
    source: str = "<config>"
    stance_rad: np.ndarray | None = None  # (J,) foot-down angle of each leg joint (rad), NaN elsewhere; None: no legs

    def stance(self) -> np.ndarray:
        """(J,) foot-down angle (rad) of the leg joints, NaN for the others (all NaN without leg joints)."""
        return np.full(len(self.joints), np.nan) if self.stance_rad is None else self.stance_rad

    @property
    def names(self) -> list[str]:
        return [c.name for c in self.joints]

    @property
    def by_name(self) -> dict[str, JointCalibration]:
        return {c.name: c for c in self.joints}

    def limits_rad(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) joint limits (J,) rad."""
        return (np.radians([c.min_deg for c in self.joints]), np.radians([c.max_deg for c in self.joints]))


def config_from_calibrations(cals: list[JointCalibration], max_speed_deg_s: float = DEFAULT_MAX_SPEED_DEG_S,
                             max_accel_deg_s2: float = DEFAULT_MAX_ACCEL_DEG_S2, source: str = "<config>"
                             ) -> DriverConfig:
    n = len(cals)
    return DriverConfig(tuple(cals), np.full(n, math.radians(max_speed_deg_s)),
                        np.full(n, math.radians(max_accel_deg_s2)), source)


def _number(item: dict, key: str, where: str, default: Any = ...) -> float:
    if key not in item:
        if default is ...:
            raise DriverConfigError(f"{where}.{key}: missing")
        return default
    v = item[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise DriverConfigError(f"{where}.{key}: expected a finite number, got {v!r}")
    return float(v)


def driver_config_from_dict(data: Any, source: str = "<config>") -> DriverConfig:
    """Read only `joints`; raise DriverConfigError naming the source and key."""
    if not isinstance(data, dict) or "joints" not in data:
        raise DriverConfigError(f"{source}: the robot YAML has no 'joints' (servo map) section")
    items = data["joints"]
    if not isinstance(items, list) or not items:
        raise DriverConfigError(f"{source}: joints: expected a non-empty list")
    cals: list[JointCalibration] = []
    speed: list[float] = []
    accel: list[float] = []
    stance: list[float] = []
    for i, item in enumerate(items):
        where = f"{source}: joints[{i}]"
        if not isinstance(item, dict):
            raise DriverConfigError(f"{where}: expected a mapping")
        name = item.get("name")
        if not isinstance(name, str) or not name:
            raise DriverConfigError(f"{where}.name: expected a string")
        sid = item.get("servo_id")
        if isinstance(sid, bool) or not isinstance(sid, int) or not 0 <= sid <= 253:
            raise DriverConfigError(f"{where}.servo_id: expected an integer 0..253, got {sid!r}")
        direction = item.get("direction", 1)
        if direction not in (1, -1) or isinstance(direction, bool):
            raise DriverConfigError(f"{where}.direction: expected 1 or -1, got {direction!r}")
        try:
            cals.append(JointCalibration(name, sid, _number(item, "zero_offset_deg", where, 0.0), int(direction),
                                         _number(item, "min_deg", where), _number(item, "max_deg", where)))
        except ValueError as exc:
            raise DriverConfigError(f"{where}: {exc}") from None
        for key, default, out in (("max_speed_deg_s", DEFAULT_MAX_SPEED_DEG_S, speed),
                                  ("max_accel_deg_s2", DEFAULT_MAX_ACCEL_DEG_S2, accel)):
            v = _number(item, key, where, default)
            if v <= 0:
                raise DriverConfigError(f"{where}.{key}: must be positive, got {v}")
            out.append(math.radians(v))
        stance.append(_stance(item, where, cals[-1]))
    names = [c.name for c in cals]
    if len(set(names)) != len(names):
        raise DriverConfigError(f"{source}: joints: duplicate joint names")
    ids = [c.servo_id for c in cals]
    if len(set(ids)) != len(ids):
        raise DriverConfigError(f"{source}: joints: duplicate servo ids")
    return DriverConfig(tuple(cals), np.array(speed), np.array(accel), source, np.array(stance))


def _stance(item: dict, where: str, cal: JointCalibration) -> float:
    """The foot-down angle (rad) of a `kind: leg` joint, NaN for other joints."""
    if item.get("kind") != "leg":
        return math.nan
    deg = _number(item, "stance_deg", where)
    if not cal.min_deg <= deg <= cal.max_deg:
        raise DriverConfigError(f"{where}.stance_deg: {deg} deg is outside the joint limits "
                                f"[{cal.min_deg}, {cal.max_deg}]")
    return math.radians(deg)


def load_driver_config(robot: str | Path) -> DriverConfig:
    """The driver configuration of a robot name (hexapod) or robot YAML path: its `joints` only.

    The file is read with the robot files' strict reader (size bound, UTF-8, no duplicate keys or
    aliases; errors name the file and quote no contents), but no planning section is interpreted."""
    try:
        path = resolve_robot_path(robot)
        data = read_yaml(path)
    except RobotConfigError as exc:
        raise DriverConfigError(str(exc)) from None
    return driver_config_from_dict(data, source=str(path))
