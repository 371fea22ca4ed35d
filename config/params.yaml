# Every node's parameters with their defaults, for `--ros-args --params-file config/params.yaml`
# (ros2 launch: parameters=[...]). Descriptions and ranges: `ros2 param describe <node> <name>`, or the
# PARAMS tables (node_params.Param) in each node's module; test/ros/test_params_file.py keeps this file equal
# to them (`python -m contact_planner.ros.params_file > config/params.yaml` writes it).
# [read-only]: set at start-up only (command line, params file); the others can also change on a running
# node (`ros2 param set`). Integers are accepted for the float parameters everywhere (the type stays double).
planner_node:
  ros__parameters:
    robots: [hexapod, centipede]  # robots served: package robot names, robot YAML paths or directories of YAMLs; a request may name only these [read-only]
    robot: hexapod  # the robot of requests that name none (one of robots)
    preload: true  # build or load every robot's atlas at start-up, in the background [read-only]
    grid: 0  # atlas grid points per axis (0: each robot's default, else at least 5); a change builds the atlases anew
    trajectory_dt: 0.02  # trajectory set-point spacing (s)
    report_true_model: false  # also simulate each fast-model plan's cycle on the full quasi-static model (in gait_json; about 0.15 s per plan on the hexapod)
    long_plan_nice: 10  # niceness added to a plan_gait_long worker process (0..19: higher keeps the fast plans' latency, lower gives the search more CPU on a loaded machine)
    repair_evaluations: 24  # with verify: MuJoCo candidates a repair may play to straighten a plan that turns in MuJoCo (physics.repair; about 0.7 s each on the hexapod; 0: only the stable re-plan of a plan that tips)
    planner_cache: 4  # ready planners kept (robot x grid; least recently used dropped) [read-only]
driver_node:
  ros__parameters:
    port: /dev/ttyUSB0  # serial device of the Dynamixel bus [read-only]
    baudrate: 1000000  # bus baud rate (bit/s) [read-only]
    robot: hexapod  # robot name or robot YAML path; only its `joints` section is read [read-only]
    mock: false  # use the in-memory bus instead of a port [read-only]
    control_rate: 50.0  # goal sync writes per second (Hz)
    feedback_rate: 10.0  # status reads per servo per second (Hz, round robin)
    safe_policy: hold  # on a fault: hold the present pose or torque_off [read-only]
    shutdown_policy: torque_off  # at shutdown: torque_off or hold [read-only]
    return_delay_us: 0.0  # servo return delay to set at start-up (us); negative leaves it [read-only]
    write_angle_limits: false  # write the joint limits into the servos' CW/CCW limits [read-only]
    latency_timer_ms: -1.0  # USB latency timer (ms) for the first reply wait; negative: sysfs or 16 [read-only]
    reply_wait_ms: 0.0  # wait for one reply (ms); 0: 4 x the measured read time, at least 5 ms [read-only]
    missing_timeout_ms: 10.0  # a servo that answers no read for this long (ms; at least two reads, the second at once) is missing: safe state [read-only]
    approach_speed: 0.5  # joint speed of the approach to a trajectory's first point (rad/s)
    approach_mode: staged  # approach to the first point: staged (feet down, then the body joints, then the leg joints) or direct (all joints together)
    max_trajectory_points: 100000  # larger trajectories are refused [read-only]
    max_lead_s: 30.0  # a trajectory whose header stamp is further ahead than this (s) is refused [read-only]
    recovery_period_s: 1.0  # seconds between recovery attempts in the safe state
    comm_window_s: 10.0  # communication errors count towards WARN for this many seconds
    watchdog_s: 0.5  # the node reports STALE when the bus thread has not run for this long (s) [read-only]
    stall_s: 1.0  # a gap this long between two control steps (s: the process was stopped or starved) aborts the running trajectory and holds the last command [read-only]
evaluation_node:
  ros__parameters:
    robot: hexapod  # robot name or YAML: body length when a gait has no GaitPlan [read-only]
    pose_topic: /vrpn_mocap/hexapod/pose  # geometry_msgs/PoseStamped of the robot's rigid body [read-only]
    up_axis: z  # world vertical axis of the motion capture: z (ROS) or y (OptiTrack Motive) [read-only]
    max_gap_s: 0.1  # a cycle with a longer interval without poses is invalid (s) [read-only]
    max_jump_m: 0.05  # a cycle with a larger position change between consecutive poses is invalid (m) [read-only]
    max_jump_rad: 0.5  # a cycle with a larger heading change between consecutive poses is invalid (rad) [read-only]
    max_clock_offset_s: 1.0  # poses stamped further from the node's clock are rejected (s) [read-only]
    settle_s: 0.5  # a cycle no pose has completed is reported once the poses have stopped arriving for this long after its end (a late but live stream is waited for up to max_clock_offset_s) (s) [read-only]
    max_tilt_deg: 5.0  # a cycle in which the rigid body's up axis tilts more from the vertical is marked tipped (deg) [read-only]
    cycles_per_trajectory: 1  # without a GaitPlan: the trajectory's duration is split into this many cycles [read-only]
    min_servo_motion_rad: 0.02  # once the driver's joint_states are heard, a cycle in which none came or no joint travelled this far is invalid (the servos did not move); 0: no check (rad) [read-only]
sim_robot_node:
  ros__parameters:
    robot: hexapod  # robot name or YAML path [read-only]
    engine: mujoco  # the simulated world: mujoco (rigid body), mujoco-ideal (level body, equal loads) or quasistatic (the planner's full model) [read-only]
    bus_link: ''  # MuJoCo engines: also serve the robot's AX-12A bus on a pty linked at this path, its servos the world's actuators (empty: follow joint_states) [read-only]
    feedback_period_s: 0.1  # MuJoCo engines on joint_states: the driver's feedback period per servo (s) [read-only]
    rigid_body: hexapod  # motion-capture rigid body name (pose topic /vrpn_mocap/<rigid_body>/pose) [read-only]
    pose_topic: ''  # pose topic; empty: /vrpn_mocap/<rigid_body>/pose [read-only]
    frame_id: world  # frame of the pose and the markers [read-only]
    up_axis: z  # world vertical axis: z (ROS, vrpn_mocap) or y (OptiTrack Motive) [read-only]
    rate_hz: 120.0  # motion-capture frame rate (Hz) [read-only]
    height_m: 0.05  # height of the rigid body above the ground (m) [read-only]
    noise_m: 0.0  # standard deviation of the position noise per frame (m) [read-only]
    noise_rad: 0.0  # standard deviation of the heading noise per frame (rad) [read-only]
    latency_s: 0.0  # delay between capture (the stamp) and publication (s) [read-only]
    dropout_rate_hz: 0.0  # expected motion-capture dropouts per second [read-only]
    dropout_s: 0.2  # length of each dropout (s) [read-only]
    seed: 0  # seed of the noise and dropouts [read-only]
    stance_tolerance_deg: 2.0  # quasistatic engine: a leg is in stance within this angle of its stance angle (deg) [read-only]
    substeps: 4  # quasistatic engine: integration steps between two joint samples [read-only]
    marker_rate_hz: 10.0  # rate of the MarkerArray (Hz); 0: none [read-only]
    track_points: 2000  # points of the track kept for the markers [read-only]
executor_node:
  ros__parameters:
    robots: [hexapod, centipede]  # robots served: package robot names, robot YAML paths or directories of YAMLs; a goal may name only these [read-only]
    robot: hexapod  # the robot of goals that name none (one of robots)
    grid: 0  # atlas grid points per axis (0: each robot's default, else at least 5) [read-only]
    trajectory_dt: 0.02  # trajectory set-point spacing (s)
    status_timeout_s: 5.0  # wait this long for the driver's ACCEPTED, STARTED (after the approach) and FINISHED (after the trajectory's end) (s)
    measure_timeout_s: 3.0  # wait this long after a cycle's end (and after FINISHED) for its measured cycle (s)
    driver_silence_s: 1.0  # abort a running goal when the driver's execution_status and joint_states are both silent this long after it accepted the trajectory (s)
    require_measurement: true  # success needs every executed cycle measured valid; false: a run with nothing publishing gait_evaluation succeeds as executed, not measured
    stop_service: driver_node/stop  # std_srvs/Trigger of the driver called on cancel and shutdown (relative: in the node's namespace) [read-only]
    preload: true  # load or build the default robot's atlas at start-up, before serving [read-only]
    repair_evaluations: 24  # goals with verify: MuJoCo candidates a repair may play to straighten a plan that turns in MuJoCo (physics.repair; about 0.7 s each on the hexapod; 0: only the stable re-plan of a plan that tips)
    record_dir: ''  # non-empty: every executed goal writes a run record (rosbag2 MCAP + summary.json, run_record) in a new folder <record_dir>/<stamp>-<robot>-<direction> [read-only]
    pose_topic: /vrpn_mocap/hexapod/pose  # with record_dir: the capture's geometry_msgs/PoseStamped recorded beside the joint states [read-only]
    record_evaluation: ''  # with record_dir: the evaluation's settings as JSON (evaluation_node parameters: up_axis, max_gap_s, min_servo_motion_rad, ...), kept in the record so that `contact-planner evaluate` re-evaluates it the same way [read-only]
