cmake_minimum_required(VERSION 3.8)
project(contact_planner_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(trajectory_msgs REQUIRED)
find_package(action_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/CycleDisplacement.msg"
  "msg/ExecutionStatus.msg"
  "msg/GaitPlan.msg"
  "srv/PlanGait.srv"
  "action/ExecuteGait.action"
  "action/PlanGaitLong.action"
  DEPENDENCIES builtin_interfaces std_msgs trajectory_msgs action_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
