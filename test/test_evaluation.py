"""Evaluation of mocap poses: planar projection (z-up and y-up), cycles in the start frame, the node."""

import json
import math
import os
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from contact_planner.evaluation import CycleEvaluator, planar_pose


def _quat_about(axis, angle):
    a = np.asarray(axis, float)
    return (*(a * math.sin(angle / 2)), math.cos(angle / 2))


def test_planar_pose_for_both_up_axes():
    u, v, yaw = planar_pose((1.0, 2.0, 0.3), _quat_about((0, 0, 1), 0.4), "z")
    assert (u, v) == (1.0, 2.0) and yaw == pytest.approx(0.4)
    # y-up (Motive): the ground plane is (z, x); a yaw about +y turns the body's x axis toward -z... here
    # forward is x, so the planar coordinates are (z, x) and yaw is measured from +z toward +x
    u, v, yaw = planar_pose((1.0, 0.3, 2.0), _quat_about((0, 1, 0), 0.0), "y")
    assert (u, v) == (2.0, 1.0) and yaw == pytest.approx(math.pi / 2)
    with pytest.raises(ValueError):
        planar_pose((0, 0, 0), (0, 0, 0, 0), "z")
    with pytest.raises(ValueError):
        planar_pose((0, 0, 0), (0, 0, 0, 1), "x")


def test_cycles_projected_on_the_start_pose_axes():
    ev = CycleEvaluator(body_length=0.3)
    ev.start(0.0, cycle_time=1.0)
    heading = 0.5  # the robot starts turned by 0.5 rad in the world
    reports = []
    for k in range(0, 301):
        t = k / 100
        # moves 0.1 m per cycle along its start heading and 0.03 m to its left, no rotation
        fwd, left = 0.1 * t, 0.03 * t
        u = fwd * math.cos(heading) - left * math.sin(heading)
        v = fwd * math.sin(heading) + left * math.cos(heading)
        reports += ev.add(t, u, v, heading)
    assert [r["cycle"] for r in reports] == [1, 2, 3]
    for r in reports:
        assert r["dx_bl"] == pytest.approx(0.1 / 0.3, abs=1e-9) and r["dy_bl"] == pytest.approx(0.1, abs=1e-9)
    assert reports[-1]["total"]["dx_bl"] == pytest.approx(1.0, abs=1e-9)


def test_yaw_unwrapping_across_pi():
    ev = CycleEvaluator(body_length=1.0)
    ev.start(0.0, 1.0)
    out = []
    for k in range(0, 201):
        t = k / 100
        out += ev.add(t, 0.0, 0.0, math.remainder(3.0 + 0.5 * t, 2 * math.pi))
    assert out[0]["dtheta_rad"] == pytest.approx(0.5, abs=1e-9) and out[1]["total"]["dtheta_rad"] == pytest.approx(1.0)


ROOT = Path(__file__).resolve().parent.parent
EXE = ROOT / "install" / "contact_planner" / "lib" / "contact_planner" / "evaluation_node"


def test_evaluation_node_reports_cycles_from_best_effort_mocap():
    import rclpy
    from builtin_interfaces.msg import Duration
    from geometry_msgs.msg import PoseStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import qos_profile_sensor_data
    from std_msgs.msg import String
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    log = open(ROOT / "log" / "test_evaluation_node.log", "w")
    proc = subprocess.Popen([str(EXE), "--ros-args", "-p", "pose_topic:=/mocap/pose", "-p", "cycle_time_s:=0.5"],
                            stdout=log, stderr=subprocess.STDOUT, env=dict(os.environ))
    rclpy.init()
    node = rclpy.create_node("mocap_sim")
    reports = []
    node.create_subscription(String, "gait_evaluation", lambda m: reports.append(json.loads(m.data)), 10)
    pose_pub = node.create_publisher(PoseStamped, "/mocap/pose", qos_profile_sensor_data)  # best effort
    traj_pub = node.create_publisher(JointTrajectory, "joint_trajectory", 10)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    th = threading.Thread(target=ex.spin, daemon=True)
    th.start()
    try:
        deadline = time.monotonic() + 20
        while (pose_pub.get_subscription_count() == 0 or traj_pub.get_subscription_count() == 0) \
                and time.monotonic() < deadline:
            time.sleep(0.1)
        traj = JointTrajectory(joint_names=["body_joint_1"],
                               points=[JointTrajectoryPoint(positions=[0.0], time_from_start=Duration(sec=2))])
        traj_pub.publish(traj)
        time.sleep(0.3)
        t0 = time.monotonic()
        while time.monotonic() - t0 < 2.0:  # 0.3 m/s forward along world x, 100 Hz
            msg = PoseStamped()
            msg.header.frame_id = "world"
            msg.pose.position.x = 0.3 * (time.monotonic() - t0)
            msg.pose.orientation.w = 1.0
            pose_pub.publish(msg)
            time.sleep(0.01)
        deadline = time.monotonic() + 5
        while len(reports) < 3 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert len(reports) >= 3, (ROOT / "log" / "test_evaluation_node.log").read_text()
        for r in reports[1:3]:  # the first cycle began 0.3 s before the poses did
            # 0.5 s cycles at 0.3 m/s = 0.15 m = 0.5 BL (body 0.3 m); allow for message timing
            assert r["dx_bl"] == pytest.approx(0.5, abs=0.1) and abs(r["dy_bl"]) < 1e-6
    finally:
        proc.terminate()
        proc.wait(10)
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
        log.close()
