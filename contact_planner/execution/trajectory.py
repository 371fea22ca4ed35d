"""Gait -> joint set-point trajectory (ROS-agnostic arrays).

Timeline of one cycle, from path sample 0: the body joints follow the path
through the samples; where the stance changes, a contact switch with the body
still (the new stance legs land during the first half of the switch duration,
then the old ones lift), and so on round to the start. Body motion
takes `cycle_period_s` per cycle in all; each switch adds `switch_duration_s`.
The robot therefore never stands on fewer legs than the smaller of the two
patterns it switches between. Positions are joint angles in rad (joint frame;
the driver applies servo offsets and signs); names come from the robot YAML.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from contact_planner.core.gait import Gait
from contact_planner.core.robot import BodyJoint, LegJoint, RobotModel, joint_specs
from contact_planner.model.kinematics import joint_angles
from contact_planner.planning.request import (
    DEFAULT_CYCLE_PERIOD_S,
    DEFAULT_SWITCH_DURATION_S,
    DEFAULT_TRAJECTORY_DT,
    MAX_TRAJECTORY_POINTS,
    PlanningError,
)

if TYPE_CHECKING:
    from contact_planner.planning.result import PlanResult

@dataclass
class JointTrajectoryArray:
    """Set-points: times (T,) s from the start; positions (T, J) rad; legs_down (T, legs) bool."""

    joint_names: list[str]
    times: np.ndarray
    positions: np.ndarray
    legs_down: np.ndarray
    leg_names: list[str]
    cycle_time_s: float  # mean over the cycles
    cycle_start_s: np.ndarray  # (cycles + 1,) start of each cycle and the end, s


def gait_trajectory(robot: RobotModel, gait: Gait, cycle_period_s: float = DEFAULT_CYCLE_PERIOD_S,
                    switch_duration_s: float = DEFAULT_SWITCH_DURATION_S, dt: float = DEFAULT_TRAJECTORY_DT,
                    cycles: int = 1) -> JointTrajectoryArray:
    """Joint set-points for `cycles` cycles of one gait (sequence_trajectory of the gait repeated)."""
    return sequence_trajectory(robot, [gait] * cycles, cycle_period_s, switch_duration_s, dt)


def plan_trajectory(robot: RobotModel, result: PlanResult) -> JointTrajectoryArray:
    """The trajectory a plan request executes: its cycle sequence at the request's timing."""
    r = result.request
    return sequence_trajectory(robot, result.sequence, r.cycle_period_s, r.switch_duration_s, r.trajectory_dt)


def _runs(stance: np.ndarray, m: int) -> list[tuple[int, int]]:
    """(first segment, count) of the runs of equal stance in a sequence (C*M, legs), split at cycle ends."""
    change = np.any(stance[1:] != stance[:-1], axis=1)
    change[m - 1 :: m] = True  # cycle boundaries
    starts = np.concatenate([[0], np.flatnonzero(change) + 1])
    return [(int(a), int(b - a)) for a, b in zip(starts, np.append(starts[1:], len(stance)), strict=True)]


def _check_sequence(robot: RobotModel, gaits: list[Gait], cycle_period_s: float, switch_duration_s: float,
                    dt: float) -> None:
    """PlanningError unless the timing is valid (s) and the gaits are the robot's, on one shape path."""
    for name, v in (("cycle_period_s", cycle_period_s), ("trajectory_dt", dt)):
        if not (math.isfinite(v) and v > 0):
            raise PlanningError(f"{name} must be positive, got {v}")
    if not (math.isfinite(switch_duration_s) and switch_duration_s >= 0):
        raise PlanningError(f"switch_duration_s must be >= 0, got {switch_duration_s}")
    if not gaits:
        raise PlanningError("cycles must be >= 1")
    for g in gaits:
        if list(g.legs) != list(robot.leg_names):
            raise PlanningError("the gait's legs do not match the robot's")
        if g.path != gaits[0].path:
            raise PlanningError("the gaits of a sequence must share one shape path")


def _leg_angles(specs: list, legs: list[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per leg: its lift joint's stance and swing angles (rad) and the joint's column (-1: no lift joint)."""
    stance_angle = np.zeros(len(legs))
    swing_angle = np.zeros(len(legs))
    leg_col = np.full(len(legs), -1)
    for j, s in enumerate(specs):
        if isinstance(s, LegJoint):
            i = legs.index(s.leg)
            stance_angle[i], swing_angle[i], leg_col[i] = math.radians(s.stance_deg), math.radians(s.swing_deg), j
    return stance_angle, swing_angle, leg_col


def _switch_points(prev: np.ndarray, new: np.ndarray, stance_angle: np.ndarray, swing_angle: np.ndarray,
                   ease: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A contact switch from stance `prev` to `new` (bool per leg), land before lift: the lift joints'
    angles (rad) and the legs counted down, (2 n, legs) each for the n = len(ease) points of each half."""
    n_half = len(ease)
    land = new & ~prev
    lift = prev & ~new
    base = np.where(prev, stance_angle, swing_angle)
    pos1 = base + np.outer(ease, np.where(land, stance_angle - swing_angle, 0.0))
    down1 = np.broadcast_to(prev, (n_half, len(prev))).copy()
    down1[-1] |= land  # landed at the end of the first half
    mid = np.where(prev | new, stance_angle, swing_angle)
    pos2 = mid + np.outer(ease, np.where(lift, swing_angle - stance_angle, 0.0))
    down2 = np.broadcast_to(new, (n_half, len(prev)))  # lifting legs count as up at once
    return np.vstack([pos1, pos2]), np.vstack([down1, down2])


def _schedule(seq: np.ndarray, m: int, cycle_period_s: float, switch_duration_s: float,
              dt: float) -> tuple[list[tuple[int, int]], np.ndarray, list[int], int]:
    """The stance runs of the sequence, whether each starts with a switch, the set-points of each run's move,
    the set-points of half a switch; PlanningError beyond MAX_TRAJECTORY_POINTS in all."""
    runs = _runs(seq, m)
    seg_time = cycle_period_s / m
    n_half = max(1, int(math.ceil(switch_duration_s / 2 / dt)))
    prevs = np.vstack([seq[-1:], seq[[a - 1 for a, _ in runs[1:]]]]) if len(runs) > 1 else seq[-1:]
    switching = np.any(np.array([seq[a] for a, _ in runs]) != prevs, axis=1) & (switch_duration_s > 0)
    moves = [max(1, int(math.ceil(count * seg_time / dt))) for _, count in runs]
    total = 1 + int(switching.sum()) * 2 * n_half + sum(moves)
    if total > MAX_TRAJECTORY_POINTS:
        raise PlanningError(f"cycles: the trajectory would have {total} set-points, the cap is "
                            f"{MAX_TRAJECTORY_POINTS} (fewer cycles, a shorter period or a longer trajectory_dt)")
    return runs, switching, moves, n_half


def _set_points(robot: RobotModel, path, specs: list, body: list, leg_col: np.ndarray, tau: np.ndarray,
                leg_pos: np.ndarray) -> np.ndarray:
    """(len(tau), joints) rad: the body joints at the path's phases tau, the leg joints at leg_pos."""
    q = np.zeros((len(tau), len(specs)))
    alpha = joint_angles(robot, path.shapes(tau))
    for j, s in body:
        q[:, j] = alpha[:, s.shape_index]
    has = leg_col >= 0
    q[:, leg_col[has]] = leg_pos[:, has]
    return q


def sequence_trajectory(robot: RobotModel, gaits: list[Gait], cycle_period_s: float = DEFAULT_CYCLE_PERIOD_S,
                        switch_duration_s: float = DEFAULT_SWITCH_DURATION_S,
                        dt: float = DEFAULT_TRAJECTORY_DT) -> JointTrajectoryArray:
    """Joint set-points for cycles executed in turn (gait.cycle_sequence), ending where they start.

    Every cycle runs the shared path once from sample 0 (as the simulator does);
    wherever the stance changes (inside a gait, or from one cycle's gait to the
    next) the body stops for a switch. The trajectory starts in the stance of
    the sequence's last segment, so repeating it is seamless. Raises
    PlanningError beyond MAX_TRAJECTORY_POINTS set-points (counted before any
    set-point is made).
    """
    _check_sequence(robot, gaits, cycle_period_s, switch_duration_s, dt)
    path = gaits[0].path
    specs = joint_specs(robot)
    legs = list(robot.leg_names)
    body = [(j, s) for j, s in enumerate(specs) if isinstance(s, BodyJoint)]
    stance_angle, swing_angle, leg_col = _leg_angles(specs, legs)

    seq = np.concatenate([g.stance() for g in gaits])  # (C*M, legs)
    times, tau, leg_pos, down, cycle_start = _timeline(seq, path.samples, stance_angle, swing_angle,
                                                       cycle_period_s, switch_duration_s, dt)
    return JointTrajectoryArray(
        joint_names=[s.name for s in specs], times=times,
        positions=_set_points(robot, path, specs, body, leg_col, tau, leg_pos), legs_down=down, leg_names=legs,
        cycle_time_s=float(cycle_start[-1]) / len(gaits), cycle_start_s=cycle_start,
    )


def _timeline(seq: np.ndarray, m: int, stance_angle: np.ndarray, swing_angle: np.ndarray, cycle_period_s: float,
              switch_duration_s: float, dt: float) -> tuple[np.ndarray, ...]:
    """The set-points' times (P,) s, path phases tau (P,) rad, leg angles (P, legs) rad and stance (P, legs) of
    the stance sequence `seq` (C*M, legs) of C cycles of M segments, and the cycles' start times (C + 1,) s
    (sequence_trajectory): the body stops for each stance switch (eased, switch_duration_s) and moves along the
    path between them."""
    runs, switching, moves, n_half = _schedule(seq, m, cycle_period_s, switch_duration_s, dt)
    seg_time = cycle_period_s / m
    prev = seq[-1]
    t_list, tau_list = [np.zeros(1)], [np.zeros(1)]
    pos_list, down_list = [np.where(prev, stance_angle, swing_angle)[None]], [prev[None]]
    t = 0.0
    cycle_start = []
    s_half = (np.arange(n_half) + 1) / n_half
    ease = 0.5 - 0.5 * np.cos(np.pi * s_half)  # smooth start and stop
    for (start, count), switch, n in zip(runs, switching, moves, strict=True):
        if start % m == 0:
            cycle_start.append(t)
        new = seq[start]
        tau0 = 2 * np.pi * start / m
        if switch:
            half = switch_duration_s / 2
            pos, down = _switch_points(prev, new, stance_angle, swing_angle, ease)
            t_list.append(t + np.concatenate([s_half * half, half + s_half * half]))
            tau_list.append(np.full(2 * n_half, tau0))
            pos_list.append(pos)
            down_list.append(down)
            t += switch_duration_s
        prev = new
        u = (np.arange(n) + 1) / n
        t_list.append(t + u * count * seg_time)
        tau_list.append(tau0 + u * (2 * np.pi * count / m))
        pos_list.append(np.broadcast_to(np.where(new, stance_angle, swing_angle), (n, len(new))))
        down_list.append(np.broadcast_to(new, (n, len(new))))
        t += count * seg_time
    cycle_start.append(t)
    return (np.concatenate(t_list), np.concatenate(tau_list), np.vstack(pos_list), np.vstack(down_list),
            np.array(cycle_start))
