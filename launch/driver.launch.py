"""Bring up the AX-12A driver: `ros2 launch contact_planner driver.launch.py port:=/dev/ttyUSB0`.

mock:=true uses the in-memory bus; port:=/dev/pts/N talks to `contact-planner emulate-bus`. Integers for
the floating-point rates (control_rate:=100) are accepted. Ctrl-C (and the launcher's second SIGINT)
leaves the shutdown policy intact: the log says "shutdown policy torque_off applied to 8 servos". The
safety parameters (safe_policy, shutdown_policy, max_trajectory_points, ...) are read-only once running:
set them here. Checked with the real `ros2 launch` (tools/setup.sh installs it from ../shared/ros2-tools).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    args = {
        "port": "/dev/ttyUSB0", "robot": "hexapod", "mock": "false", "control_rate": "50.0",
        "feedback_rate": "10.0", "safe_policy": "hold", "shutdown_policy": "torque_off", "approach_speed": "0.5",
        "approach_mode": "staged", "max_trajectory_points": "100000",
    }
    return LaunchDescription(
        [DeclareLaunchArgument(k, default_value=v) for k, v in args.items()]
        + [Node(package="contact_planner", executable="driver_node", name="driver_node", output="screen",
                parameters=[{k: LaunchConfiguration(k) for k in args}])]
    )
