"""Gait -> joint set-point trajectory (ROS-agnostic arrays).

Timeline of one cycle, from the first arc's start sample: a contact switch
(the body still: the new stance legs land during the first half of the switch
duration, then the old ones lift), the body joints follow the path through the
arc's samples, the next switch, and so on round to the start. Body motion
takes `cycle_period_s` per cycle in all; each switch adds `switch_duration_s`.
The robot therefore never stands on fewer legs than the smaller of the two
patterns it switches between. Positions are joint angles in rad (joint frame;
the driver applies servo offsets and signs); names come from the robot YAML.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .gait import Gait
from .robot import JointSpec, RobotModel
from .solvers.base import arcs_of

DEFAULT_STANCE_DEG = 0.0
DEFAULT_SWING_DEG = 30.0


@dataclass
class JointTrajectoryArray:
    """Set-points: times (T,) s from the start; positions (T, J) rad; legs_down (T, legs) bool."""

    joint_names: list[str]
    times: np.ndarray
    positions: np.ndarray
    legs_down: np.ndarray
    leg_names: list[str]
    cycle_time_s: float


def joint_specs(robot: RobotModel) -> list[JointSpec]:
    """The robot's joints from its YAML, or defaults (body_joint_k, leg_<name>) where it has none."""
    if robot.joints:
        return list(robot.joints)
    lim = math.degrees(robot.joint_limit)
    specs = [JointSpec(f"body_joint_{k + 1}", "body", 0, 0.0, 1, -lim, lim, shape_index=k)
             for k in range(robot.n_joints)]
    specs += [JointSpec(f"leg_{leg.name}", "leg", 0, 0.0, 1, -10.0, 60.0, leg=leg.name,
                        stance_deg=DEFAULT_STANCE_DEG, swing_deg=DEFAULT_SWING_DEG) for leg in robot.legs]
    return specs


def gait_trajectory(robot: RobotModel, gait: Gait, cycle_period_s: float = 4.0, switch_duration_s: float = 0.4,
                    dt: float = 0.02, cycles: int = 1) -> JointTrajectoryArray:
    """Joint set-points for `cycles` cycles of a gait, ending where they start."""
    for name, v in (("cycle_period_s", cycle_period_s), ("dt", dt)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be positive, got {v}")
    if not (math.isfinite(switch_duration_s) and switch_duration_s >= 0):
        raise ValueError(f"switch_duration_s must be >= 0, got {switch_duration_s}")
    if cycles < 1:
        raise ValueError(f"cycles must be >= 1, got {cycles}")
    if list(gait.legs) != list(robot.leg_names):
        raise ValueError("the gait's legs do not match the robot's")
    specs = joint_specs(robot)
    legs = list(robot.leg_names)
    body = [(j, s) for j, s in enumerate(specs) if s.kind == "body"]
    legj = [(j, s) for j, s in enumerate(specs) if s.kind == "leg"]
    stance_angle = np.zeros(len(legs))
    swing_angle = np.zeros(len(legs))
    leg_col = np.full(len(legs), -1)
    for j, s in legj:
        i = legs.index(s.leg)
        stance_angle[i], swing_angle[i], leg_col[i] = math.radians(s.stance_deg), math.radians(s.swing_deg), j

    m = gait.samples
    table = np.array(gait.patterns, bool)
    arcs = arcs_of(np.array(gait.labels))
    seg_time = cycle_period_s / m
    t_list, q_list, down_list = [], [], []

    def emit(times, tau, leg_pos, down):
        q = np.zeros((len(times), len(specs)))
        r = gait.radius_rad * np.stack([np.sin(tau), np.cos(tau)], -1)
        alpha = r @ robot.basis.T
        for j, s in body:
            q[:, j] = alpha[:, s.shape_index]
        for i in range(len(legs)):
            if leg_col[i] >= 0:
                q[:, leg_col[i]] = leg_pos[:, i]
        t_list.append(times)
        q_list.append(q)
        down_list.append(down)

    # the first set-point: the start pose (last arc's stance, body at the first arc's start)
    prev = table[arcs[-1][2]]
    emit(np.zeros(1), np.array([2 * np.pi * arcs[0][0] / m]),
         np.where(prev, stance_angle, swing_angle)[None], prev[None])
    t = 0.0
    for _c in range(cycles):
        for start, count, p in arcs:
            new = table[p]
            tau0 = 2 * np.pi * start / m
            if len(arcs) > 1 and switch_duration_s > 0:
                half = switch_duration_s / 2
                n_half = max(1, int(math.ceil(half / dt)))
                s = (np.arange(n_half) + 1) / n_half
                ease = 0.5 - 0.5 * np.cos(np.pi * s)  # smooth start and stop
                land = new & ~prev
                lift = prev & ~new
                base = np.where(prev, stance_angle, swing_angle)
                pos1 = base + np.outer(ease, np.where(land, stance_angle - swing_angle, 0.0))
                down1 = np.broadcast_to(prev, (n_half, len(legs))).copy()
                down1[-1] |= land  # landed at the end of the first half
                mid = np.where(prev | new, stance_angle, swing_angle)
                pos2 = mid + np.outer(ease, np.where(lift, swing_angle - stance_angle, 0.0))
                down2 = np.broadcast_to(new, (n_half, len(legs)))  # lifting legs count as up at once
                times = t + np.concatenate([s * half, half + s * half])
                emit(times, np.full(2 * n_half, tau0), np.vstack([pos1, pos2]), np.vstack([down1, down2]))
                t += switch_duration_s
            prev = new
            duration = count * seg_time
            n = max(1, int(math.ceil(duration / dt)))
            s = (np.arange(n) + 1) / n
            tau = tau0 + s * (2 * np.pi * count / m)
            leg_pos = np.broadcast_to(np.where(new, stance_angle, swing_angle), (n, len(legs)))
            emit(t + s * duration, tau, leg_pos, np.broadcast_to(new, (n, len(legs))))
            t += duration
    return JointTrajectoryArray(
        joint_names=[s.name for s in specs], times=np.concatenate(t_list), positions=np.vstack(q_list),
        legs_down=np.vstack(down_list), leg_names=legs, cycle_time_s=t / cycles,
    )
