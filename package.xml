<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>contact_planner</name>
  <version>0.1.0</version>
  <description>Contact planning for multi-legged robots by spin-model duality: RFT connection atlas, Helmholtz potentials, Potts/Ising ground states, gait trajectories, and an AX-12A Dynamixel driver.</description>
  <maintainer email="maintainers@contact-planner.dev">contact_planner maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>contact_planner_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-serial</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- the AX-12A bus (hexapod_driver.bus): ros-jazzy-dynamixel-sdk, or `pip install dynamixel-sdk` -->
  <exec_depend>dynamixel_sdk</exec_depend>
  <!-- CMA-ES of the free-path search (path_search): no Debian package; rosdep installs it with pip -->
  <exec_depend>python3-cma-pip</exec_depend>
  <!-- the MuJoCo world (contact_planner.physics): no Debian package; rosdep's pip key, or `pip install mujoco` -->
  <exec_depend>python3-mujoco-pip</exec_depend>
  <!-- videos of a MuJoCo run (physics.video) -->
  <exec_depend>python3-imageio</exec_depend>
  <!-- run records as rosbag2 with MCAP storage (run_record): no Debian package; rosdep's pip key, or `pip install rosbags` -->
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- launch/*.launch.py: `ros2 launch contact_planner bringup.launch.py` -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ros2launch</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
