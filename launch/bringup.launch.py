"""The whole loop with `ros2 launch contact_planner bringup.launch.py [sim:=true] [world:=mujoco] [namespace:=NS]
[robot:=...]`.

sim:=true (default) also starts the simulated robot that publishes the motion-capture pose and an emulated
AX-12A bus (a link of its own per launch, the driver's port): with world:=mujoco (default) the simulated robot
serves the bus itself, its MuJoCo actuators the servos; with world:=quasistatic `contact-planner emulate-bus
--link` emulates the servos and the simulated robot steps the planner's quasi-static model. It gives
the driver, the simulated capture and the evaluation the emulator's settings (hexapod_driver.emulator.
SIM_NODE_PARAMS, the same as `contact-planner loop`). sim:=false drives the real bus on `port` and evaluates the
poses on `mocap_topic` (start the motion-capture driver yourself, see docs/hardware.md). `params_file`
(default: the installed config/params.yaml) holds every node's parameters; port, robot and mocap_topic
override it. `robot:=<robot YAML>` is served by the planner. `enclaves:=/contact_planner` runs each node in its
SROS2 enclave /contact_planner/<node> (docs/hardware.md, isolating a robot). Every name is relative: with
`namespace:=hx` the topics, services and the action are under /hx (the executor stops /hx/driver_node/stop).
`record_dir:=DIR` records every executed goal (executor_node's run records; `contact-planner runs DIR`).

Send goals while the launch runs, from another shell on the same ROS domain (not `contact-planner loop`,
which starts a second chain of its own):

    ros2 action send_goal --feedback /execute_gait contact_planner_interfaces/action/ExecuteGait \
        "{robot: hexapod, direction: lateral, contact_switches: 6, pair: true, cycles: 2}"

(with a namespace: /hx/execute_gait). Ctrl-C stops every node; the driver applies its shutdown policy
("shutdown policy torque_off applied to 8 servos" in its log) while the emulator answers on until the bus
is quiet. A launch killed by SIGTERM or SIGKILL leaves no node behind: each node (node_main) and the
emulator stop when their parent process is gone.
On the PyPI route (no launch packages) `contact-planner loop` starts the same processes itself.
"""

import json
import os
import tempfile

from ament_index_python.packages import get_package_prefix, get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessIO
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

from hexapod_driver.config import load_driver_config
from hexapod_driver.emulator import EMULATED_NICE, SIM_NODE_PARAMS

PACKAGE_ROBOTS = ["hexapod", "centipede"]  # planner_node's default `robots`


def _chain(context):
    cfg = context.launch_configurations
    sim = cfg["sim"].strip().lower() in ("true", "1", "yes")
    robot, ns, params = cfg["robot"], cfg["namespace"].strip("/"), cfg["params_file"]
    mocap = cfg["mocap_topic"]
    link = cfg["link"] or os.path.join(tempfile.gettempdir(), f"contact_planner_ax12_{os.getpid()}")
    common = {"robot": robot}

    enclaves = cfg["enclaves"].rstrip("/")

    def node(executable, extra=None, prefix=None):
        sim_params = SIM_NODE_PARAMS.get(executable, {}) if sim else {}
        return Node(package="contact_planner", executable=executable, name=executable, exec_name=executable,
                    namespace=ns,
                    output="screen", parameters=[params, {**common, **sim_params, **(extra or {})}],
                    ros_arguments=["--enclave", f"{enclaves}/{executable}"] if enclaves else None, prefix=prefix)

    # on the emulated bus the driver runs at the emulator's raised priority, as in `contact-planner loop` (where
    # that is not permitted, nice says so and runs it at the normal one)
    driver = node("driver_node", {"port": link if sim else cfg["port"]},
                  prefix=f"nice -n {EMULATED_NICE}" if sim and cfg["driver_nice"] == "true" else None)
    record = {}
    if cfg["record_dir"]:  # run records of every executed goal (executor_node record_dir), evaluated alike offline
        ev = SIM_NODE_PARAMS.get("evaluation_node", {}) if sim else {}
        record = {"record_dir": cfg["record_dir"], "pose_topic": mocap,  # a JSON string, not read as YAML
                  "record_evaluation": ParameterValue(json.dumps(ev), value_type=str)}
    others = [node("executor_node", {"stop_service": "driver_node/stop", **record}),
              node("planner_node", {"robots": list(dict.fromkeys([*PACKAGE_ROBOTS, robot]))}),
              node("evaluation_node", {"pose_topic": mocap})]
    if not sim:
        return [driver, *others]
    world = cfg["world"].strip().lower()
    if world not in ("mujoco", "quasistatic"):
        raise RuntimeError(f"world must be mujoco or quasistatic, got {world[:40]!r}")
    if world == "mujoco":
        # the simulated robot serves the bus itself: its MuJoCo actuators are the servos the driver commands;
        # it answers on after Ctrl-C until the driver has let go of the bus
        sim_robot = node("sim_robot_node", {"pose_topic": mocap, "engine": "mujoco", "bus_link": link})
        started_w = []

        def on_world(event):  # it logs "simulated <robot> (mujoco) on ..." once the bus answers
            if started_w or b"simulated " not in event.text:
                return None
            started_w.append(True)
            return [driver]

        return [sim_robot, RegisterEventHandler(OnProcessIO(target_action=sim_robot, on_stdout=on_world,
                                                            on_stderr=on_world)), *others]
    ids = ",".join(str(c.servo_id) for c in load_driver_config(robot).joints)
    exe = os.path.join(get_package_prefix("contact_planner"), "lib", "contact_planner", "contact-planner")
    # the emulator answers on after Ctrl-C until the driver has let go of the bus (emulator.serve); launch's
    # SIGTERM comes after sigterm_timeout, later than the emulator's own limit
    emulator = ExecuteProcess(cmd=[exe, "emulate-bus", "--ids", ids, "--link", link], name="emulator",
                              output="screen", sigterm_timeout="15", sigkill_timeout="5")
    started = []

    def on_device(_event):  # the emulator prints its device once the bus answers: then the driver opens it
        if started:
            return None
        started.append(True)
        return [driver]

    return [emulator, RegisterEventHandler(OnProcessIO(target_action=emulator, on_stdout=on_device)),
            *others, node("sim_robot_node", {"pose_topic": mocap, "engine": "quasistatic"})]


def generate_launch_description():
    share = get_package_share_directory("contact_planner")
    return LaunchDescription([
        DeclareLaunchArgument("sim", default_value="true", description="emulated bus and simulated robot"),
        DeclareLaunchArgument("robot", default_value="hexapod", description="robot name or robot YAML path"),
        DeclareLaunchArgument("world", default_value="mujoco",
                              description="sim:=true: the simulated robot's world, mujoco (it serves the bus, its "
                                          "actuators the servos) or quasistatic (the emulator's servos, the "
                                          "planner's model)"),
        DeclareLaunchArgument("namespace", default_value="", description="namespace of every node and name"),
        DeclareLaunchArgument("port", default_value="/dev/ttyUSB0", description="servo bus (sim:=false)"),
        DeclareLaunchArgument("mocap_topic", default_value="vrpn_mocap/hexapod/pose",
                              description="PoseStamped of the robot (relative: in the namespace; a real "
                                          "motion-capture driver's topic is absolute, e.g. /vrpn_mocap/hexapod/pose)"),
        DeclareLaunchArgument("link", default_value="",
                              description="emulated bus link path (sim:=true; default: one per launch in the "
                                          "temporary folder)"),
        DeclareLaunchArgument("driver_nice", default_value="false",
                              description="sim:=true: run the driver at the emulator's raised priority"),
        DeclareLaunchArgument("enclaves", default_value="",
                              description="SROS2: each node runs in the enclave <enclaves>/<node name> "
                                          "(e.g. /contact_planner; docs/hardware.md); empty: none"),
        DeclareLaunchArgument("record_dir", default_value="",
                              description="non-empty: every executed goal's run record (rosbag2 + summary.json) here"),
        DeclareLaunchArgument("params_file", default_value=os.path.join(share, "config", "params.yaml")),
        OpaqueFunction(function=_chain),
    ])
