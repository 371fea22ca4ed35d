"""evaluation_node: motion-capture poses in, displacement per gait cycle out.

Subscribes to `pose_topic` (geometry_msgs/PoseStamped) with a best-effort
subscription, which matches both best-effort (vrpn_mocap) and reliable
(natnet_ros2) publishers (a BEST_AVAILABLE subscription created before the
publisher appears settles on reliable and then misses best-effort data) and to
`joint_trajectory` (a new trajectory starts a run); publishes one JSON
report per completed cycle on `gait_evaluation` (std_msgs/String) and logs it.
Parameters: robot (hexapod: its body length), pose_topic
(/vrpn_mocap/hexapod/pose), up_axis (z | y), cycle_time_s (0: the
trajectory's duration divided by cycles_per_trajectory), cycles_per_trajectory (1).
"""

from __future__ import annotations

import json

import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, QoSReliabilityPolicy
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory

from .evaluation import CycleEvaluator, planar_pose
from .robot import load_robot


class EvaluationNode(Node):
    def __init__(self):
        super().__init__("evaluation_node")
        for k, v in {"robot": "hexapod", "pose_topic": "/vrpn_mocap/hexapod/pose", "up_axis": "z",
                     "cycle_time_s": 0.0, "cycles_per_trajectory": 1}.items():
            self.declare_parameter(k, v)
        g = lambda k: self.get_parameter(k).value  # noqa: E731
        self.up = g("up_axis")
        planar_pose((0, 0, 0), (0, 0, 0, 1), self.up)  # validates the parameter
        self.eval = CycleEvaluator(load_robot(g("robot")).body_length)
        qos = QoSProfile(depth=50, reliability=QoSReliabilityPolicy.BEST_EFFORT)
        self.create_subscription(PoseStamped, g("pose_topic"), self.on_pose, qos)
        self.create_subscription(JointTrajectory, "joint_trajectory", self.on_trajectory, 10)
        self.pub = self.create_publisher(String, "gait_evaluation", 10)

    def _stamp(self, header) -> float:
        t = header.stamp.sec + header.stamp.nanosec * 1e-9
        return t if t > 0 else self.get_clock().now().nanoseconds * 1e-9

    def on_trajectory(self, msg: JointTrajectory) -> None:
        if not msg.points:
            return
        end = msg.points[-1].time_from_start
        duration = end.sec + end.nanosec * 1e-9
        cycle = self.get_parameter("cycle_time_s").value or duration / max(
            1, int(self.get_parameter("cycles_per_trajectory").value))
        try:
            self.eval.start(self.get_clock().now().nanoseconds * 1e-9, cycle)
        except ValueError as exc:
            self.get_logger().error(f"cannot evaluate this trajectory: {exc}")
            return
        self.get_logger().info(f"run started: cycles of {cycle:.2f} s")

    def on_pose(self, msg: PoseStamped) -> None:
        p, o = msg.pose.position, msg.pose.orientation
        try:
            u, v, yaw = planar_pose((p.x, p.y, p.z), (o.x, o.y, o.z, o.w), self.up)
        except ValueError as exc:
            self.get_logger().warn(f"pose ignored: {exc}", throttle_duration_sec=5.0)
            return
        for report in self.eval.add(self._stamp(msg.header), u, v, yaw):
            self.pub.publish(String(data=json.dumps(report)))
            self.get_logger().info(
                f"cycle {report['cycle']}: dx {report['dx_bl']:+.3f} BL, dy {report['dy_bl']:+.3f} BL, "
                f"dtheta {report['dtheta_rad']:+.3f} rad (mean so far dx {report['mean_per_cycle']['dx_bl']:+.3f},"
                f" dy {report['mean_per_cycle']['dy_bl']:+.3f} BL/cyc)")


def main(args=None) -> None:
    rclpy.init(args=args)
    node = None
    try:
        node = EvaluationNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
