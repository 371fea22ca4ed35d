"""Robot models loaded from YAML: geometry, shape basis, legs, contact patterns.

Frames and units: SI units and radians inside. The body frame has x forward
(towards the head), y to the left, theta counter-clockwise; its origin is the
mean of the segment midpoints and its heading the mean of the segment headings.
Segments are numbered head (0) to tail; body joint k is the heading of segment
k minus the heading of segment k + 1.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from contact_planner.core.physics_spec import PhysicsSpec, read_physics
from hexapod_driver.robot_file import KeyReader, RobotConfigError, read_yaml, resolve_robot_path

MAX_GRID = 81  # atlas grid points per axis (cost ~ grid^2 x patterns x legs: hexapod 81 ~ 15x its default)
MAX_SEGMENTS = 32
MAX_LEGS = 32
MAX_RULE_LEGS = 20  # rule-based contact patterns enumerate 2^legs combinations
MAX_PATTERNS = 1024  # contact patterns (the centipede has 794): the atlas holds one field per pattern
SERVO_RANGE_DEG = 300.0  # AX-12A: 0..1023 ticks over 300 deg, centred; a servo angle is within +-150 deg


@dataclass(frozen=True)
class Leg:
    name: str
    segment: int  # 0-based, head to tail
    side: int  # +1 left, -1 right


@dataclass(frozen=True)
class Friction:
    """Ground model. Coulomb: mu along/across the segment; viscous: drag coefficients."""

    model: str  # "coulomb" | "viscous"
    along: float
    across: float


@dataclass(frozen=True)
class JointSpec:
    """One actuated joint's servo map (degrees, servo frame); a BodyJoint or a LegJoint."""

    name: str
    servo_id: int
    zero_offset_deg: float
    direction: int
    min_deg: float
    max_deg: float
    kind: ClassVar[str] = ""


@dataclass(frozen=True)
class BodyJoint(JointSpec):
    """A body joint: angle = shape coordinate `shape_index` (rad)."""

    shape_index: int = 0
    kind: ClassVar[str] = "body"


@dataclass(frozen=True)
class LegJoint(JointSpec):
    """A leg joint: at `stance_deg` the foot is down, at `swing_deg` lifted."""

    leg: str = ""
    stance_deg: float = 0.0
    swing_deg: float = 0.0
    kind: ClassVar[str] = "leg"


@dataclass(frozen=True)
class RobotModel:
    """A multi-legged robot: a chain of segments, one leg pair per segment."""

    name: str
    n_segments: int
    segment_length: float  # m
    leg_length: float  # m
    shape_names: tuple[str, ...]
    basis: np.ndarray  # (n_joints, 2): joint angles = basis @ r
    shape_range: float  # rad, atlas grid spans +-shape_range
    joint_limit: float  # rad
    grid: int
    friction: Friction
    legs: tuple[Leg, ...]
    patterns: np.ndarray  # (N, n_legs) bool, stance legs
    mirror_legs: np.ndarray  # (n_legs,) int, leg index of the contralateral partner
    min_stance: int
    gait_radius: float  # rad
    gait_samples: int
    joints: tuple[JointSpec, ...] = ()
    source: str = ""
    servo_no_load_rpm: float = 59.0  # body-joint servo no-load speed (AX-12A at 12 V)
    servo_speed_margin: float = 0.5  # usable fraction of it (YAML servo.speed_margin)
    physics: PhysicsSpec = PhysicsSpec()  # the rigid-body world's parameters (YAML physics:)
    load_model: str = "static"  # the true model's normal loads (YAML load: static | equal); fast models: equal
    stable_margin_m: float | None = None  # the default stability margin (YAML stable_margin_m; None: the
    # formula of loads.default_margin, from the foot lift and the centre-of-mass height)
    com_offset_m: float = 0.0  # the centre of mass's offset along the body x axis (m, towards the head) from the
    # body origin (YAML body.com_offset_m): where the static loads balance the weight (model/loads.py)

    @property
    def servo_speed_limit(self) -> float:
        """Largest body-joint speed a gait may ask for, rad/s (no-load speed times the margin)."""
        return self.servo_no_load_rpm * 2 * math.pi / 60 * self.servo_speed_margin

    @property
    def body_length(self) -> float:
        """Body length in m (sum of segment lengths)."""
        return self.n_segments * self.segment_length

    @property
    def leg_names(self) -> tuple[str, ...]:
        return tuple(leg.name for leg in self.legs)

    @property
    def n_joints(self) -> int:
        return self.n_segments - 1

    def mirror_patterns(self) -> np.ndarray:
        """Index map I -> I' (contralateral legs swapped), shape (N,)."""
        swapped = self.patterns[:, self.mirror_legs]
        return match_rows(self.patterns, swapped)

    def pattern_names(self, index: int) -> list[str]:
        return [n for n, on in zip(self.leg_names, self.patterns[index], strict=True) if on]

    def cache_key(self) -> dict[str, Any]:
        """Every input that changes the connection atlas or the true model's tables (a centre-of-mass offset
        moves the static loads; named only when set, so the tables of a robot without one keep their names)."""
        return ({"com_offset_m": self.com_offset_m} if self.com_offset_m else {}) | {
            "n_segments": self.n_segments,
            "segment_length": self.segment_length,
            "leg_length": self.leg_length,
            "basis": np.round(self.basis, 15).tolist(),
            "friction": [self.friction.model, self.friction.along, self.friction.across],
            "legs": [[leg.segment, leg.side] for leg in self.legs],
            "patterns": np.packbits(self.patterns, axis=1).tolist(),
        }


def match_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Index i of a for each row of b (rows of b must all occur in a)."""
    weights = 1 << np.arange(a.shape[1], dtype=np.int64)
    ka = a.astype(np.int64) @ weights
    kb = b.astype(np.int64) @ weights
    order = np.argsort(ka)
    pos = np.searchsorted(ka[order], kb)
    pos = np.clip(pos, 0, len(ka) - 1)
    idx = order[pos]
    if not np.array_equal(ka[idx], kb):
        raise RobotConfigError("contacts: the pattern set is not closed under the mirror map")
    return idx


# --------------------------------------------------------------------------- YAML


def load_robot(robot: str | Path) -> RobotModel:
    """Load and validate a robot model by name or YAML path."""
    path = resolve_robot_path(robot)
    return robot_from_dict(read_yaml(path), source=str(path))


def robot_from_dict(data: Any, source: str = "<robot>") -> RobotModel:
    """Build a RobotModel from a parsed YAML mapping; raises RobotConfigError."""
    if not isinstance(data, dict):
        raise RobotConfigError(f"{source}: the top level must be a mapping")
    rd = KeyReader(data, source)
    name, n_seg, seg_len, leg_len, com = _read_body(rd)
    names, basis, shape_range, joint_limit, grid = _read_shape(rd, n_seg)
    friction = _read_friction(rd)
    load, margin = _read_load(rd, data)
    legs = _read_legs(rd, n_seg)
    mirror = _mirror_map(rd, legs)
    patterns, min_stance = _read_patterns(rd, legs)
    radius, samples = _read_gait(rd, basis, joint_limit)
    joints = _read_joints(rd, legs, n_seg - 1) if "joints" in data else ()
    no_load_rpm, speed_margin = _read_servo(rd)
    robot = RobotModel(
        name=name, n_segments=n_seg, segment_length=seg_len, leg_length=leg_len,
        shape_names=tuple(names), basis=basis, shape_range=shape_range,
        joint_limit=joint_limit, grid=grid, friction=friction,
        legs=tuple(legs), patterns=patterns, mirror_legs=mirror, min_stance=min_stance,
        gait_radius=radius, gait_samples=samples, joints=joints, source=source,
        servo_no_load_rpm=no_load_rpm, servo_speed_margin=speed_margin,
        physics=read_physics(rd, leg_len), load_model=load, stable_margin_m=margin, com_offset_m=com,
    )
    robot.mirror_patterns()  # raises if the pattern set is not mirror-closed
    return robot


def _read_body(rd: KeyReader) -> tuple[str, int, float, float, float]:
    """name, body.segments, body.segment_length_m, body.leg_length_m and body.com_offset_m (m; the centre of
    mass inside the body)."""
    name = rd.get("name", str)
    if not 0 < len(name) <= 64 or not name.isprintable():
        raise rd.fail("name", "expected 1 to 64 printable characters")
    n_seg = rd.get("body.segments", int)
    if not 2 <= n_seg <= MAX_SEGMENTS:
        raise rd.fail("body.segments", f"need 2 to {MAX_SEGMENTS} segments, got {n_seg}")
    seg_len = rd.positive("body.segment_length_m")
    leg_len = rd.positive("body.leg_length_m")
    com = rd.get("body.com_offset_m", float, 0.0)
    if abs(com) >= n_seg * seg_len / 2 - 1e-12:  # at the head's tip or beyond
        raise rd.fail("body.com_offset_m", f"a centre of mass {com} m from the body origin is outside the body "
                                           f"(within +-{n_seg * seg_len / 2:g} m, half the body length)")
    return name, n_seg, seg_len, leg_len, float(com)


def _read_shape(rd: KeyReader, n_seg: int) -> tuple[list[str], np.ndarray, float, float, int]:
    """shape: the names, the basis (joints, 2), the atlas range and the joint limit (rad), the grid."""
    basis_kind = rd.get("shape.basis", str)
    names = rd.get("shape.names", list)
    if len(names) != 2 or not all(isinstance(n, str) for n in names):
        raise rd.fail("shape.names", "expected two shape-variable names")
    n_joints = n_seg - 1
    if basis_kind == "joints":
        if n_joints != 2:
            raise rd.fail("shape.basis", f"'joints' needs exactly 2 body joints, the body has {n_joints}")
        basis = np.eye(2)
    elif basis_kind == "travelling_wave":
        k = rd.positive("shape.spatial_waves")
        i = np.arange(1, n_joints + 1)
        basis = np.stack([np.cos(2 * np.pi * k * i / n_joints), np.sin(2 * np.pi * k * i / n_joints)], 1)
    else:
        raise rd.fail("shape.basis", f"expected 'joints' or 'travelling_wave', got {basis_kind!r}")
    shape_range = math.radians(rd.positive("shape.range_deg"))
    joint_limit = math.radians(rd.positive("shape.joint_limit_deg"))
    if joint_limit >= math.pi:
        raise rd.fail("shape.joint_limit_deg", "a body joint limit must be below 180 degrees")
    if basis_kind == "joints" and shape_range > joint_limit + 1e-12:
        raise rd.fail("shape.range_deg", "the atlas range exceeds the joint limit")
    grid = rd.get("shape.grid", int)
    if not 5 <= grid <= MAX_GRID:
        raise rd.fail("shape.grid", f"need 5 to {MAX_GRID} grid points per axis, got {grid}")
    return names, basis, shape_range, joint_limit, grid


def _read_friction(rd: KeyReader) -> Friction:
    """friction: coulomb (mu_along, mu_across) or viscous (c_along, c_across)."""
    model = rd.get("friction.model", str)
    if model == "coulomb":
        along, across = rd.positive("friction.mu_along"), rd.positive("friction.mu_across")
    elif model == "viscous":
        along, across = rd.positive("friction.c_along"), rd.positive("friction.c_across")
    else:
        raise rd.fail("friction.model", f"expected 'coulomb' or 'viscous', got {model!r}")
    return Friction(model, along, across)


def _read_load(rd: KeyReader, data: dict) -> tuple[str, float | None]:
    """The load model and the optional stability margin stable_margin_m (m)."""
    load = rd.get("load", str, "static")
    if load not in ("equal", "static"):
        raise rd.fail("load", f"expected 'static' (force and moment balance of the weight, the true model's "
                              f"default) or 'equal' (the paper's equal shares), got {load!r}")
    margin = None
    if "stable_margin_m" in data:
        margin = rd.get("stable_margin_m", float)
        if not 0 <= margin <= 0.5:
            raise rd.fail("stable_margin_m", f"a stability margin in [0, 0.5] m, got {margin}")
    return load, margin


def _read_gait(rd: KeyReader, basis: np.ndarray, joint_limit: float) -> tuple[float, int]:
    """gait: the default circle's radius (rad; within the joint limit) and samples."""
    radius = math.radians(rd.positive("gait.radius_deg", 60.0))
    samples = rd.get("gait.samples", int, 48)
    if samples < 4:
        raise rd.fail("gait.samples", f"need at least 4 samples, got {samples}")
    joint_peak = float(np.max(np.abs(basis).sum(1))) * radius
    if joint_peak > joint_limit + 1e-9:
        raise rd.fail("gait.radius_deg", "the default gait circle leaves the joint limits")
    return radius, samples


def _read_servo(rd: KeyReader) -> tuple[float, float]:
    """servo: the no-load speed (rpm) and the share of it the paths may use."""
    no_load_rpm = rd.positive("servo.no_load_rpm", 59.0)
    speed_margin = rd.positive("servo.speed_margin", 0.5)
    if speed_margin > 1:
        raise rd.fail("servo.speed_margin", f"a fraction of the no-load speed (0 < margin <= 1), got {speed_margin}")
    return no_load_rpm, speed_margin


def _read_legs(rd: KeyReader, n_seg: int) -> list[Leg]:
    items = rd.get("legs", list)
    if not items:
        raise rd.fail("legs", "no legs")
    if len(items) > MAX_LEGS:
        raise rd.fail("legs", f"at most {MAX_LEGS} legs, got {len(items)}")
    legs: list[Leg] = []
    for i, item in enumerate(items):
        key = f"legs[{i}]"
        if not isinstance(item, dict):
            raise rd.fail(key, "expected a mapping with name, segment, side")
        sub = KeyReader(item, rd.source, f"{key}.")
        lname = sub.get("name", str)
        seg = sub.get("segment", int)
        side = sub.get("side", str)
        if not 1 <= seg <= n_seg:
            raise rd.fail(f"{key}.segment", f"segment {seg} outside 1..{n_seg}")
        if side not in ("left", "right"):
            raise rd.fail(f"{key}.side", f"expected 'left' or 'right', got {side!r}")
        legs.append(Leg(lname, seg - 1, 1 if side == "left" else -1))
    names = [leg.name for leg in legs]
    if len(set(names)) != len(names):
        raise rd.fail("legs", "duplicate leg names")
    if len({(leg.segment, leg.side) for leg in legs}) != len(legs):
        raise rd.fail("legs", "two legs on the same side of one segment")
    return legs


def _mirror_map(rd: KeyReader, legs: list[Leg]) -> np.ndarray:
    where = {(leg.segment, leg.side): i for i, leg in enumerate(legs)}
    mirror = []
    for leg in legs:
        j = where.get((leg.segment, -leg.side))
        if j is None:
            raise rd.fail("legs", f"leg {leg.name} has no contralateral partner (mirror map undefined)")
        mirror.append(j)
    return np.array(mirror)


def _pattern_list(rd: KeyReader, key: str, legs: list[Leg]) -> list[tuple[bool, ...]]:
    items = rd.get(key, list, [])
    names = [leg.name for leg in legs]
    out = []
    for i, item in enumerate(items):
        if not isinstance(item, list) or not all(isinstance(n, str) for n in item):
            raise rd.fail(f"{key}[{i}]", "expected a list of leg names")
        unknown = [n for n in item if n not in names]
        if unknown:
            raise rd.fail(f"{key}[{i}]", f"unknown legs {unknown}")
        out.append(tuple(n in item for n in names))
    return out


def _read_patterns(rd: KeyReader, legs: list[Leg]) -> tuple[np.ndarray, int]:
    n = len(legs)
    sides = np.array([leg.side for leg in legs])
    if "patterns" in (rd.data.get("contacts") or {}):
        if len(rd.get("contacts.patterns", list, [])) > MAX_PATTERNS:
            raise rd.fail("contacts.patterns", f"at most {MAX_PATTERNS} patterns")
        pats = sorted(set(_pattern_list(rd, "contacts.patterns", legs)))
        if not pats:
            raise rd.fail("contacts.patterns", "the explicit list is empty")
        arr = np.array(pats, dtype=bool)
        return arr, int(arr.sum(1).min())
    lo = rd.get("contacts.min_stance", int)
    hi = rd.get("contacts.max_stance", int, n)
    if not 1 <= lo <= hi <= n:
        raise rd.fail("contacts.min_stance", f"need 1 <= min_stance <= max_stance <= {n}, got {lo}..{hi}")
    unilateral = rd.get("contacts.exclude_unilateral", bool, False)
    if n > MAX_RULE_LEGS:
        raise rd.fail("contacts.min_stance", f"rule-based patterns enumerate 2^legs combinations: at most "
                                             f"{MAX_RULE_LEGS} legs (have {n}); list contacts.patterns instead")
    for key in ("contacts.exclude", "contacts.include"):
        if len(rd.get(key, list, [])) > MAX_PATTERNS:
            raise rd.fail(key, f"at most {MAX_PATTERNS} patterns")
    combos = np.array(list(itertools.product([False, True], repeat=n)), dtype=bool)[:, ::-1]
    count = combos.sum(1)
    keep = (count >= lo) & (count <= hi)
    if unilateral:
        left = (combos & (sides > 0)).any(1)
        right = (combos & (sides < 0)).any(1)
        keep &= left & right
    rule_pats = {tuple(bool(v) for v in row) for row in combos[keep]}
    rule_pats -= set(_pattern_list(rd, "contacts.exclude", legs))
    rule_pats |= set(_pattern_list(rd, "contacts.include", legs))
    if not rule_pats:
        raise rd.fail("contacts", "the rules leave no contact pattern")
    if len(rule_pats) > MAX_PATTERNS:
        raise rd.fail("contacts", f"the rules give {len(rule_pats)} contact patterns, at most {MAX_PATTERNS} "
                                  "(raise min_stance, lower max_stance or exclude patterns)")
    arr = np.array(sorted(rule_pats, key=lambda p: (-sum(p), p[::-1])), dtype=bool)
    return arr, int(min(lo, arr.sum(1).min()))


DEFAULT_STANCE_DEG = 0.0  # a leg joint's stance and swing angles where the YAML has no joints
DEFAULT_SWING_DEG = 30.0


def joint_specs(robot: RobotModel) -> list[JointSpec]:
    """The robot's joints from its YAML, or defaults (body_joint_k, leg_<name>) where it has none."""
    if robot.joints:
        return list(robot.joints)
    lim = math.degrees(robot.joint_limit)
    specs: list[JointSpec] = [BodyJoint(f"body_joint_{k + 1}", 0, 0.0, 1, -lim, lim, shape_index=k)
             for k in range(robot.n_joints)]
    specs += [LegJoint(f"leg_{leg.name}", 0, 0.0, 1, -10.0, 60.0, leg=leg.name,
                       stance_deg=DEFAULT_STANCE_DEG, swing_deg=DEFAULT_SWING_DEG) for leg in robot.legs]
    return specs


def _read_joints(rd: KeyReader, legs: list[Leg], n_joints: int) -> tuple[JointSpec, ...]:
    items = rd.get("joints", list)
    leg_names = {leg.name for leg in legs}
    specs: list[JointSpec] = []
    for i, item in enumerate(items):
        key = f"joints[{i}]"
        if not isinstance(item, dict):
            raise rd.fail(key, "expected a mapping")
        sub = KeyReader(item, rd.source, f"{key}.")
        kind = sub.get("kind", str)
        spec = dict(
            name=sub.get("name", str), servo_id=sub.get("servo_id", int),
            zero_offset_deg=sub.get("zero_offset_deg", float, 0.0),
            direction=sub.get("direction", int, 1),
            min_deg=sub.get("min_deg", float), max_deg=sub.get("max_deg", float),
        )
        js: JointSpec
        if kind == "body":
            js = BodyJoint(**spec, shape_index=sub.get("shape_index", int))
        elif kind == "leg":
            js = LegJoint(**spec, leg=sub.get("leg", str), stance_deg=sub.get("stance_deg", float),
                          swing_deg=sub.get("swing_deg", float))
        else:
            raise sub.fail("kind", f"expected 'body' or 'leg', got {kind!r}")
        if js.direction not in (1, -1):
            raise rd.fail(f"{key}.direction", "expected 1 or -1")
        if not 0 <= js.servo_id <= 253:
            raise rd.fail(f"{key}.servo_id", f"servo ids are 0..253, got {js.servo_id}")
        if js.min_deg >= js.max_deg:
            raise rd.fail(f"{key}.min_deg", "min_deg must be below max_deg")
        if not math.isfinite(js.zero_offset_deg):
            raise rd.fail(f"{key}.zero_offset_deg", "must be finite")
        for k in ("min_deg", "max_deg"):  # the servo angle of the limit: direction x angle + zero offset
            servo = js.direction * getattr(js, k) + js.zero_offset_deg
            if abs(servo) > SERVO_RANGE_DEG / 2 + 1e-9:
                raise rd.fail(f"{key}.{k}", f"{getattr(js, k)} deg is servo angle {servo:.1f} deg, beyond the "
                                            f"servo's {SERVO_RANGE_DEG:.0f} deg range (+-{SERVO_RANGE_DEG / 2:.0f})")
        if isinstance(js, BodyJoint) and not 0 <= js.shape_index < n_joints:
            raise rd.fail(f"{key}.shape_index", f"body joint index outside 0..{n_joints - 1}")
        if isinstance(js, LegJoint):
            if js.leg not in leg_names:
                raise rd.fail(f"{key}.leg", f"unknown leg {js.leg!r}")
            for k in ("stance_deg", "swing_deg"):
                if not js.min_deg <= getattr(js, k) <= js.max_deg:
                    raise rd.fail(f"{key}.{k}", "outside the joint limits")
        specs.append(js)
    names = [s.name for s in specs]
    if len(set(names)) != len(names):
        raise rd.fail("joints", "duplicate joint names")
    ids = [s.servo_id for s in specs]
    if len(set(ids)) != len(ids):
        raise rd.fail("joints", "duplicate servo ids")
    return tuple(specs)
