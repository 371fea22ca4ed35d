"""Messages of the project's nodes: ids and times of stamps, trajectories, gait plans and cycles.

Times go through hexapod_driver.trajectory_msg (exact float seconds <-> (sec, nanosec)), so the
planner, the executor, the driver and the evaluation read a trajectory's times alike. A gait's id is
the stamp of its trajectory, "<sec>.<nanosec:09d>".
"""

from __future__ import annotations

from builtin_interfaces.msg import Duration, Time
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from contact_planner.execution import executed_plan
from contact_planner_interfaces.msg import CycleDisplacement, GaitPlan
from hexapod_driver.trajectory_msg import duration_from_seconds, seconds_from_duration
from hexapod_driver.trajectory_msg import stamp_id as trajectory_stamp_id

NAN = float("nan")


def stamp_id(stamp: Time) -> str:
    """The trajectory / gait id: "<sec>.<nanosec:09d>" of a header stamp (trajectory_msg.stamp_id)."""
    return trajectory_stamp_id(stamp.sec, stamp.nanosec)


def time_s(stamp: Time) -> float:
    """A stamp in seconds (trajectory_msg.seconds_from_duration: correctly rounded)."""
    return seconds_from_duration(stamp.sec, stamp.nanosec)


def duration_msg(t: float) -> Duration:
    """t seconds as a Duration, rounded to the nearest nanosecond exactly (trajectory_msg.duration_from_seconds)."""
    sec, nanosec = duration_from_seconds(t)
    return Duration(sec=sec, nanosec=nanosec)


def trajectory_msg(tr, stamp: Time) -> JointTrajectory:
    """JointTrajectoryArray -> trajectory_msgs/JointTrajectory stamped `stamp` (its id)."""
    msg = JointTrajectory()
    msg.header.stamp = stamp
    msg.joint_names = list(tr.joint_names)
    for t, q in zip(tr.times, tr.positions, strict=True):
        msg.points.append(JointTrajectoryPoint(positions=[float(v) for v in q], time_from_start=duration_msg(t)))
    return msg


def cycle_msg(gait_id: str, index: int, value: dict, predicted: dict | None, stamp: Time | None = None,
              valid: bool = True, reason: str = "") -> CycleDisplacement:
    """A CycleDisplacement from displacement dicts (or Displacement values) dx_bl, dy_bl, dtheta_rad."""
    value = value.to_dict() if hasattr(value, "to_dict") else value
    predicted = predicted.to_dict() if hasattr(predicted, "to_dict") else predicted
    m = CycleDisplacement(gait_id=gait_id, cycle_index=int(index), valid=valid, reason=reason)
    m.header.frame_id = CycleDisplacement.FRAME_ID  # the body frame at the cycle's start
    if stamp is not None:
        m.header.stamp = stamp
    m.dx_bl, m.dy_bl, m.dtheta_rad = (float(value[k]) for k in ("dx_bl", "dy_bl", "dtheta_rad"))
    p = predicted or {}
    m.predicted_dx_bl, m.predicted_dy_bl, m.predicted_dtheta_rad = (
        float(p.get(k, NAN)) for k in ("dx_bl", "dy_bl", "dtheta_rad"))
    return m


def gait_plan_msg(ex: executed_plan.ExecutedPlan, stamp: Time) -> GaitPlan:
    """The GaitPlan of an execution whose trajectory is stamped `stamp`."""
    gid = stamp_id(stamp)
    msg = GaitPlan(gait_id=gid, robot=ex.robot.name, body_length_m=float(ex.robot.body_length),
                   cycle_start_s=[float(t) for t in ex.cycle_start_s], gait_json=ex.gait_json())
    msg.header.stamp = stamp
    msg.predicted = [cycle_msg(gid, k, p, p, stamp, True, "prediction") for k, p in enumerate(ex.predicted)]
    return msg


def gait_plan_qos() -> QoSProfile:
    return QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
