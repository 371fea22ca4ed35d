"""The whole loop on a robot computer with apt ROS: `ros2 launch contact_planner bringup.launch.py`.

sim:=true (default) also starts the emulated AX-12A bus (`contact-planner emulate-bus --link`, the
driver's port is the link) and the simulated robot that publishes the motion-capture pose;
sim:=false drives the real bus on `port` and evaluates the poses on `mocap_topic` (start the
motion-capture driver yourself, see docs/hardware.md). `params_file` (default: the installed
config/params.yaml) holds every node's parameters; port, robot and mocap_topic override it.
Then execute a gait through the action, e.g. with `contact-planner loop --hardware` on the same domain.
On the PyPI route (no launch packages) `contact-planner loop` starts the same processes itself.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess, TimerAction
from launch.conditions import IfCondition, UnlessCondition
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node

EMULATED_PORT = "/tmp/contact_planner_ax12_bus"
SERVO_IDS = "1..8"


def generate_launch_description():
    share = get_package_share_directory("contact_planner")
    sim, robot = LaunchConfiguration("sim"), LaunchConfiguration("robot")
    params, mocap = LaunchConfiguration("params_file"), LaunchConfiguration("mocap_topic")
    port = PythonExpression(["'", EMULATED_PORT, "' if '", sim, "' == 'true' else '", LaunchConfiguration("port"),
                             "'"])
    common = {"robot": robot}

    def node(executable, extra=None, condition=None):
        return Node(package="contact_planner", executable=executable, name=executable, output="screen",
                    parameters=[params, {**common, **(extra or {})}], condition=condition)

    emulator = ExecuteProcess(cmd=["contact-planner", "emulate-bus", "--ids", LaunchConfiguration("servo_ids"),
                                   "--link", EMULATED_PORT], output="screen", condition=IfCondition(sim))
    driver = node("driver_node", {"port": port})
    return LaunchDescription([
        DeclareLaunchArgument("sim", default_value="true", description="emulated bus and simulated robot"),
        DeclareLaunchArgument("robot", default_value="hexapod"),
        DeclareLaunchArgument("port", default_value="/dev/ttyUSB0", description="servo bus (sim:=false)"),
        DeclareLaunchArgument("mocap_topic", default_value="/vrpn_mocap/hexapod/pose"),
        DeclareLaunchArgument("servo_ids", default_value=SERVO_IDS, description="emulated servo ids (sim:=true)"),
        DeclareLaunchArgument("params_file", default_value=os.path.join(share, "config", "params.yaml")),
        emulator,
        # the driver opens the port at start-up: give the emulator a moment to create its link
        TimerAction(period=1.0, actions=[driver], condition=IfCondition(sim)),
        node("driver_node", {"port": port}, UnlessCondition(sim)),
        node("executor_node"),
        node("planner_node"),
        node("sim_robot_node", {"pose_topic": mocap}, IfCondition(sim)),
        node("evaluation_node", {"pose_topic": mocap}),
    ])
