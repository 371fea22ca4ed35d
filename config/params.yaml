# Every node's parameters with their defaults, for `--ros-args --params-file config/params.yaml`
# (ros2 launch: parameters=[...]). Descriptions and ranges: `ros2 param describe <node> <name>`, or the
# PARAMS / PARAMETERS tables in each node's module; test/test_params_file.py keeps this file equal to them.
# Read-only parameters need a restart; the others can change on a running node.
planner_node:
  ros__parameters:
    robots: [hexapod, centipede]  # robots served: package robot names, robot YAML paths or directories of YAMLs; a request may name only these
    robot: hexapod  # the robot of requests that name none (one of robots)
    preload: true  # build or load every robot's atlas at start-up, in the background
    grid: 0  # atlas grid points per axis (0: each robot's default, else at least 5); a change builds the atlases anew
    trajectory_dt: 0.02  # trajectory set-point spacing (s)
    planner_cache: 4  # ready planners kept (robot x grid; least recently used dropped)
    long_plan_nice: 10  # niceness added to a plan_gait_long worker process (0..19: higher keeps the fast plans' latency, lower gives the search more CPU on a loaded machine)
    report_true_model: false  # also simulate each fast-model plan's cycle on the full quasi-static model (in gait_json; about 0.15 s per plan on the hexapod)
driver_node:
  ros__parameters:
    port: /dev/ttyUSB0  # serial device of the Dynamixel bus
    baudrate: 1000000  # bus baud rate (bit/s)
    robot: hexapod  # robot name or robot YAML path; only its `joints` section is read
    mock: false  # use the in-memory bus instead of a port
    control_rate: 50.0  # goal sync writes per second (Hz)
    feedback_rate: 10.0  # status reads per servo per second (Hz, round robin)
    safe_policy: hold  # on a fault: hold the present pose or torque_off
    shutdown_policy: torque_off  # at shutdown: torque_off or hold
    return_delay_us: 0.0  # servo return delay to set at start-up (us); negative leaves it
    write_angle_limits: false  # write the joint limits into the servos' CW/CCW limits
    latency_timer_ms: -1.0  # USB latency timer (ms) for the first reply wait; negative: sysfs or 16
    reply_wait_ms: 0.0  # wait for one reply (ms); 0: 4 x the measured read time, at least 5 ms
    missing_after: 3  # consecutive missed replies that mark a servo missing (safe state)
    approach_speed: 0.5  # joint speed of the approach to a trajectory's first point (rad/s)
    approach_mode: staged  # approach to the first point: staged (feet down, then the body joints, then the leg joints) or direct (all joints together)
    max_trajectory_points: 100000  # larger trajectories are refused
    recovery_period_s: 1.0  # seconds between recovery attempts in the safe state
    comm_window_s: 10.0  # communication errors count towards WARN for this many seconds
    watchdog_s: 0.5  # the node reports STALE when the bus thread has not run for this long (s)
evaluation_node:
  ros__parameters:
    robot: hexapod  # robot name or YAML: body length when a gait has no GaitPlan
    pose_topic: /vrpn_mocap/hexapod/pose  # geometry_msgs/PoseStamped of the robot's rigid body
    up_axis: z  # world vertical axis of the motion capture: z (ROS) or y (OptiTrack Motive)
    max_gap_s: 0.1  # a cycle with a longer interval without poses is invalid (s)
    max_jump_m: 0.05  # a cycle with a larger position change between consecutive poses is invalid (m)
    max_jump_rad: 0.5  # a cycle with a larger heading change between consecutive poses is invalid (rad)
    max_clock_offset_s: 1.0  # poses stamped further from the node's clock are rejected (s)
    settle_s: 0.5  # a cycle no pose completed is reported once poses stopped arriving this long after its end (s)
    cycles_per_trajectory: 1  # without a GaitPlan: the trajectory's duration is split into this many cycles
sim_robot_node:
  ros__parameters:
    robot: hexapod  # robot name or YAML path
    rigid_body: hexapod  # motion-capture rigid body name (pose topic /vrpn_mocap/<rigid_body>/pose)
    pose_topic: ''  # pose topic; empty: /vrpn_mocap/<rigid_body>/pose
    frame_id: world  # frame of the pose and the markers
    up_axis: z  # world vertical axis: z (ROS, vrpn_mocap) or y (OptiTrack Motive)
    rate_hz: 120.0  # motion-capture frame rate (Hz)
    height_m: 0.05  # height of the rigid body above the ground (m)
    noise_m: 0.0  # standard deviation of the position noise per frame (m)
    noise_rad: 0.0  # standard deviation of the heading noise per frame (rad)
    latency_s: 0.0  # delay between capture (the stamp) and publication (s)
    dropout_rate_hz: 0.0  # expected motion-capture dropouts per second
    dropout_s: 0.2  # length of each dropout (s)
    seed: 0  # seed of the noise and dropouts
    stance_tolerance_deg: 2.0  # a leg is in stance within this angle of its stance angle (deg)
    substeps: 4  # integration steps between two joint samples
    marker_rate_hz: 10.0  # rate of the MarkerArray (Hz); 0: none
    track_points: 2000  # points of the track kept for the markers
executor_node:
  ros__parameters:
    robot: hexapod  # default robot for goals that name none
    grid: 0  # atlas grid points per shape axis; 0: the robot YAML's
    trajectory_dt: 0.02  # s between joint set-points
    status_timeout_s: 5.0  # wait this long for the driver's ACCEPTED / STARTED / FINISHED
    measure_timeout_s: 3.0  # after FINISHED, wait this long for the last measured cycles
    stop_service: /driver_node/stop  # std_srvs/Trigger called on cancel
    preload: true  # load (or build) the default robot's atlas at start-up, before serving
