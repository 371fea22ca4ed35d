"""Run records of offline MuJoCo runs: what the executor would record had the world been the robot.

`rollout_record` plays an execution's set-points as the driver writes them (driven_trajectory) through the
MuJoCo world of `world_robot` (which may differ from the planner's robot in its physics: friction, masses,
servo gain) and records what a lab would: the joint angles the servos report (read at `joint_rate_hz`), the
capture's pose of the middle segment (position, heading and tilt), the driver's start and end; the record's
cycles are the evaluation core's. Identification and its tests use these like recorded runs (quickly, no ROS).
"""

from __future__ import annotations

import numpy as np

from contact_planner.core.robot import RobotModel
from contact_planner.execution.run_record import RunRecord, record_from_tracks
from contact_planner.physics.driven import driven_trajectory
from contact_planner.physics.rollout import rollout


def rollout_record(planner_robot: RobotModel, world_robot: RobotModel, ex, label: str,
                   joint_rate_hz: float = 10.0, pose_noise_m: float = 0.0, seed: int = 0) -> RunRecord:
    """The record of execution `ex` (planned for `planner_robot`) run in the MuJoCo world of `world_robot`."""
    tr = ex.trajectory
    run = rollout(world_robot, driven_trajectory(world_robot, tr))
    names = list(run.info["joint_names"])
    order = [names.index(n) for n in tr.joint_names]
    jq = np.asarray(run.info["joints"], float)[:, order]
    track = np.column_stack([run.track, run.info["up"]])
    pred = [[p[k] for k in ("dx_bl", "dy_bl", "dtheta_rad")] for p in ex.predicted]
    rec = record_from_tracks(planner_robot, label, ex.cycle_start_s, list(tr.joint_names), tr.times, tr.positions,
                             run.track[:, 0], jq, track, predicted=pred, joint_rate_hz=joint_rate_hz,
                             pose_noise_m=pose_noise_m, seed=seed, source="mujoco rollout", gait_json=ex.gait_json())
    rec.summary = {"physics": [c.to_dict() for c in run.cycles]}
    return rec
