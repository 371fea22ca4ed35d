"""The ROS 2 adapters: every rclpy and interface import of contact_planner (nodes, the loop's processes)."""
