"""MJCF text of a robot model: a chain of box segments on yaw hinges, one lift-hinge leg per foot.

Frames: the world is z up with the floor at z = 0; a segment's body frame has x towards the head, y
to the left, its origin at the segment's midpoint at mid-height. Segment 0 (the head) is the root;
segment k+1 hangs on a hinge at its head end about -z, so the hinge angle is joint k = heading of
segment k minus heading of segment k+1 (robot.py's convention). A leg's hinge axis is +x on the left
and -x on the right, so a positive angle lifts the foot outwards on both sides (the trajectories'
joint frame). Actuators are AX-12A position servos (physics.spec), named and ordered as the robot's
joints (core.robot.joint_specs).

`ideal=True` writes the project's quasi-static assumptions instead: the head on planar joints (x, y,
yaw) at the stance height, so the body stays level; each foot on a vertical slide pressed down by a
force actuator (the rollout sets it to the weight over the stance feet, equal loads) and lifted at
once in swing; no belly contact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from xml.sax.saxutils import quoteattr

from contact_planner.core.robot import BodyJoint, LegJoint, RobotModel, joint_specs

GRAVITY = 9.81  # m/s^2
FOOT_MASS_KG = 0.001  # the foot sphere (the leg link carries the leg's mass)


@dataclass(frozen=True)
class Layout:
    """What the rollout needs to know of a generated model (names in MuJoCo's namespace)."""

    joint_names: tuple[str, ...]  # actuated joints, in the robot's joint order (= position actuators)
    segment_bodies: tuple[str, ...]
    foot_geoms: tuple[str, ...]  # in the robot's leg order
    belly_geoms: tuple[str, ...]
    press_actuators: tuple[str, ...]  # ideal mode: one force actuator per leg, leg order
    weight_n: float
    stance_height_m: float  # height of the segments' mid-plane with every foot down


def _f(*v: float) -> str:
    return " ".join(f"{x:.6g}" for x in v)


def robot_mjcf(robot: RobotModel, ideal: bool = False) -> tuple[str, Layout]:
    """The MJCF text of `robot` (full rigid-body or the idealised mode) and its layout."""
    ph = robot.physics
    specs = joint_specs(robot)
    masses = [ph.segment_mass_kg * (ph.head_mass_factor if k == 0 else 1.0) for k in range(robot.n_segments)]
    weight = GRAVITY * (sum(masses) + (ph.leg_mass_kg + FOOT_MASS_KG) * len(robot.legs))
    chain = _Chain(robot, specs, ideal, masses)
    lines = chain.segment(0, "      ")
    order = [leg.name for leg in robot.legs]
    chain.feet.sort(key=[f"foot_{n}" for n in order].index)  # the robot's leg order
    chain.presses.sort(key=[f"press_{n}" for n in order].index)
    actuators, names = _actuators(robot, specs, ideal, chain.presses, weight)
    sensors = _sensors(chain, names)
    z0 = ph.foot_radius_m + ph.leg_drop_m
    layout = Layout(joint_names=tuple(names), segment_bodies=tuple(chain.segments), foot_geoms=tuple(chain.feet),
                    belly_geoms=tuple(chain.bellies), press_actuators=tuple(chain.presses), weight_n=weight,
                    stance_height_m=z0)
    return _document(robot, z0, lines, actuators, sensors), layout


class _Chain:
    """The body tree of `robot`: segment k+1 nested in segment k, its legs in it; collects the names made."""

    def __init__(self, robot: RobotModel, specs: list, ideal: bool, masses: list[float]):
        ph = robot.physics
        self.robot, self.ideal, self.masses = robot, ideal, masses
        self.legs_of = {s.leg: s for s in specs if isinstance(s, LegJoint)}
        self.body_of = {s.shape_index: s for s in specs if isinstance(s, BodyJoint)}
        self.length, self.width, self.height = robot.segment_length, ph.segment_width_m, ph.segment_height_m
        self.reach = ph.foot_reach_m if ph.foot_reach_m is not None else robot.leg_length  # foot from the axis, m
        self.offset = min(ph.shoulder_offset_m, self.reach)
        speed = robot.servo_no_load_rpm * 2 * math.pi / 60  # rad/s
        damping = ph.stall_torque_nm / speed  # back-EMF: torque falls to zero at the no-load speed
        self.joint_attr = f'damping="{damping:.6g}" armature="{ph.armature_kg_m2:.6g}" limited="true"'
        self.segments: list[str] = []
        self.feet: list[str] = []
        self.bellies: list[str] = []
        self.presses: list[str] = []

    def segment(self, k: int, indent: str) -> list[str]:
        """Lines of segment k's body contents (its joint, box, sites, legs, the next segment's body)."""
        name = f"segment_{k + 1}"
        self.segments.append(name)
        length, width, height = self.length, self.width, self.height
        out = self._joint(k, indent)
        belly = f"{name}_box"
        self.bellies.append(belly)
        contact = 'contype="0" conaffinity="0"' if self.ideal else 'contype="0" conaffinity="1"'
        out.append(f'{indent}<geom name="{belly}" type="box" size="{_f(length / 2, width / 2, height / 2)}" '
                   f'mass="{self.masses[k]:.6g}" rgba="0.85 0.55 0.2 1" {contact}/>')
        out.append(f'{indent}<site name="{name}_frame" pos="0 0 0" size="0.002"/>')
        out.append(f'{indent}<site name="{belly}_touch" type="box" pos="{_f(0, 0, -height / 2)}" '
                   f'size="{_f(length / 2 + 0.002, width / 2 + 0.002, 0.004)}" rgba="0 0 0 0"/>')
        for leg in self.robot.legs:
            if leg.segment == k:
                out += self._leg(leg, indent)
        if k + 1 < self.robot.n_segments:
            out.append(f'{indent}<body name="segment_{k + 2}" pos="{_f(-length, 0, 0)}">')
            out += self.segment(k + 1, indent + "  ")
            out.append(f"{indent}</body>")
        return out

    def _joint(self, k: int, indent: str) -> list[str]:
        """The head's root joints (free, or planar when ideal) or segment k's yaw hinge."""
        if k == 0:
            if self.ideal:
                return [f'{indent}<joint name="root_x" type="slide" axis="1 0 0"/>',
                        f'{indent}<joint name="root_y" type="slide" axis="0 1 0"/>',
                        f'{indent}<joint name="root_yaw" type="hinge" axis="0 0 1"/>']
            return [f'{indent}<freejoint name="root"/>']
        js = self.body_of[k - 1]
        return [f'{indent}<joint name={quoteattr(js.name)} type="hinge" axis="0 0 -1" '
                f'pos="{_f(self.length / 2, 0, 0)}" '
                f'range="{_f(math.radians(js.min_deg), math.radians(js.max_deg))}" {self.joint_attr}/>']

    def _leg(self, leg, indent: str) -> list[str]:
        """One leg's body: its lift hinge (or the ideal mode's press slide), link, foot and touch site."""
        ph = self.robot.physics
        side = leg.side
        foot = f"foot_{leg.name}"
        self.feet.append(foot)
        out = []
        if self.ideal:
            out.append(f'{indent}<body name="leg_{leg.name}_body" pos="{_f(0, side * self.reach, 0)}">')
            out.append(f'{indent}  <joint name="press_{leg.name}" type="slide" axis="0 0 1" '
                       f'range="{_f(-0.01, 0.02)}" limited="true" damping="2"/>')
            tip: tuple[float, float, float] = (0.0, 0.0, -ph.leg_drop_m)
            self.presses.append(f"press_{leg.name}")
        else:
            spec = self.legs_of.get(leg.name)
            if spec is None:
                raise ValueError(f"leg {leg.name} has no joint in the robot's joints")
            tip = (0.0, side * (self.reach - self.offset), -ph.leg_drop_m)
            out.append(f'{indent}<body name="leg_{leg.name}_body" pos="{_f(0, side * self.offset, 0)}">')
            out.append(f'{indent}  <joint name={quoteattr(spec.name)} type="hinge" axis="{_f(side, 0, 0)}" '
                       f'range="{_f(math.radians(spec.min_deg), math.radians(spec.max_deg))}" {self.joint_attr}/>')
        out.append(f'{indent}  <geom type="capsule" fromto="{_f(0, 0, 0, *tip)}" size="0.003" '
                   f'mass="{ph.leg_mass_kg:.6g}" contype="0" conaffinity="0" rgba="0.3 0.3 0.3 1"/>')
        out.append(f'{indent}  <geom name="{foot}" type="sphere" pos="{_f(*tip)}" size="{ph.foot_radius_m:.6g}" '
                   f'mass="{FOOT_MASS_KG}" contype="0" conaffinity="1" rgba="0.1 0.6 0.2 1"/>')
        out.append(f'{indent}  <site name="{foot}_touch" type="sphere" pos="{_f(*tip)}" '
                   f'size="{ph.foot_radius_m * 1.6:.6g}" rgba="0 0 0 0"/>')
        out.append(f"{indent}</body>")
        return out


def _actuators(robot: RobotModel, specs: list, ideal: bool, presses: list[str],
               weight: float) -> tuple[list[str], list[str]]:
    """Position servos (AX-12A: kp, stall torque) on the actuated joints, force motors on the presses;
    and the actuated joints' names."""
    ph = robot.physics
    servo = (f'kp="{ph.servo_kp_nm_per_rad:.6g}" forcelimited="true" '
             f'forcerange="{_f(-ph.stall_torque_nm, ph.stall_torque_nm)}"')
    actuators, names = [], []
    for s in specs:
        if isinstance(s, BodyJoint) or not ideal:
            lo, hi = math.radians(s.min_deg), math.radians(s.max_deg)
            actuators.append(f'    <position name={quoteattr(s.name)} joint={quoteattr(s.name)} {servo} '
                             f'ctrlrange="{_f(lo, hi)}" ctrllimited="true"/>')
            names.append(s.name)
    for p in presses:
        actuators.append(f'    <motor name="{p}" joint="{p}" ctrlrange="{_f(-weight, weight)}" ctrllimited="true"/>')
    return actuators, names


def _sensors(chain: _Chain, names: list[str]) -> list[str]:
    """Segment frames, feet touch and velocity, bellies' touch, actuator forces (the rollout's order)."""
    sensors = []
    for seg in chain.segments:
        sensors += [f'    <framepos objtype="site" objname="{seg}_frame"/>',
                    f'    <framexaxis objtype="site" objname="{seg}_frame"/>',
                    f'    <framezaxis objtype="site" objname="{seg}_frame"/>']
    for foot in chain.feet:
        sensors += [f'    <touch site="{foot}_touch"/>', f'    <framelinvel objtype="geom" objname="{foot}"/>']
    for belly in chain.bellies:
        sensors.append(f'    <touch site="{belly}_touch"/>')
    for n in names:
        sensors.append(f"    <actuatorfrc actuator={quoteattr(n)}/>")
    return sensors


def _document(robot: RobotModel, z0: float, chain: list[str], actuators: list[str], sensors: list[str]) -> str:
    """The MJCF document: options, contact defaults, floor and light, the body chain at height z0 (m)."""
    ph = robot.physics
    mu = ph.mu if ph.mu is not None else 0.5 * (robot.friction.along + robot.friction.across)
    return "\n".join([
        f"<mujoco model={quoteattr(robot.name)}>",
        '  <compiler angle="radian" autolimits="true"/>',
        f'  <option timestep="{ph.timestep_s:.6g}" integrator="implicitfast" cone="elliptic" '
        f'impratio="{ph.impratio:.6g}" gravity="0 0 {-GRAVITY}"/>',
        "  <default>",
        f'    <geom friction="{mu:.6g} 0.005 0.0001" solref="{ph.solref_timeconst_s:.6g} 1" condim="3"/>',
        "  </default>",
        "  <visual><global offwidth=\"1280\" offheight=\"720\"/></visual>",
        "  <asset>",
        '    <texture name="grid" type="2d" builtin="checker" width="512" height="512" '
        'rgb1="0.82 0.82 0.82" rgb2="0.7 0.7 0.7"/>',
        '    <material name="floor" texture="grid" texrepeat="10 10" texuniform="true"/>',
        "  </asset>",
        "  <worldbody>",
        '    <light pos="0 0 3" dir="0 0 -1" directional="true"/>',
        '    <geom name="floor" type="plane" size="0 0 0.05" material="floor" contype="1" conaffinity="1"/>',
        f'    <body name="segment_1" pos="{_f(0, 0, z0)}">',
        *chain,
        "    </body>",
        "  </worldbody>",
        "  <actuator>", *actuators, "  </actuator>",
        "  <sensor>", *sensors, "  </sensor>",
        "</mujoco>",
    ])
