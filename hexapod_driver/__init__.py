"""The AX-12A driver of the hexapod, and the pieces every node of the project shares.

The driver: `ax12` (control table, units), `config` (the robot file's `joints` section), `bus` and
`emulator` (the SDK bus, a mock and a pty servo chain), `motion` (validation, approach, limiter),
`health`, `servo_io`, `driver` (the core), `loop` (its scheduler), `driver_node` (the ROS node).
Shared with contact_planner, which depends on this package and never the reverse
(docs/architecture.md): `robot_file` (the strict robot-file reader, robot names to files),
`node_params` (the parameter mechanism of the five nodes), `node_main` (their main), `trajectory_msg`
(exact time and trajectory message conversion).
"""
