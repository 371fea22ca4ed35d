"""Set-points as the driver writes them: the command limiter at the control rate, held between writes.

The driver (hexapod_driver.motion.CommandLimiter) tracks a trajectory within each joint's speed and
acceleration limits and writes the goals at `control_rate_hz`; a servo holds each goal until the next
write. `driven_trajectory` gives that goal stream as a trajectory (two points per write: the goal and
its hold), so an offline physics run sees what the servos are told, not the planner's ideal set-points.
"""

from __future__ import annotations

import numpy as np

from contact_planner.core.robot import RobotModel
from contact_planner.execution.trajectory import JointTrajectoryArray
from hexapod_driver.config import load_driver_config
from hexapod_driver.motion import CommandLimiter

DEFAULT_CONTROL_RATE_HZ = 50.0  # driver_node's control_rate default
HOLD_EPS_S = 1e-4


def driven_trajectory(robot: RobotModel, traj: JointTrajectoryArray,
                      control_rate_hz: float = DEFAULT_CONTROL_RATE_HZ) -> JointTrajectoryArray:
    """The goals the driver writes for `traj` (limited, zero-order hold at the control rate)."""
    cfg = load_driver_config(robot.source)
    by_name = {c.name: k for k, c in enumerate(cfg.joints)}
    cols = [by_name[n] for n in traj.joint_names]
    lo = np.radians([cfg.joints[k].min_deg for k in cols])
    hi = np.radians([cfg.joints[k].max_deg for k in cols])
    limiter = CommandLimiter(traj.positions[0], cfg.max_speed[cols], cfg.max_accel[cols], lo, hi)
    dt = 1.0 / control_rate_hz
    t_w = np.arange(traj.times[0], traj.times[-1] + dt, dt)
    q_ref = np.stack([np.interp(t_w, traj.times, traj.positions[:, j]) for j in range(traj.positions.shape[1])], -1)
    v_ref = np.gradient(q_ref, dt, axis=0)
    goals = np.array([limiter.track(q_ref[k], v_ref[k], dt).copy() for k in range(len(t_w))])
    times = np.empty(2 * len(t_w) - 1)
    times[0::2] = t_w
    times[1::2] = t_w[1:] - HOLD_EPS_S  # the goal holds until just before the next write
    pos = np.repeat(goals, 2, axis=0)[:-1]
    down_idx = np.clip(np.searchsorted(traj.times, times, side="right") - 1, 0, len(traj.times) - 1)
    return JointTrajectoryArray(joint_names=list(traj.joint_names), times=times, positions=pos,
                                legs_down=traj.legs_down[down_idx], leg_names=list(traj.leg_names),
                                cycle_time_s=traj.cycle_time_s, cycle_start_s=traj.cycle_start_s)
