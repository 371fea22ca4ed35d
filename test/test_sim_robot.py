"""Simulated robot: online stepping equals simulate_trajectory; motion-capture model; the node over rclpy."""

import math
import time

import numpy as np
import pytest

from contact_planner.execution.evaluation import planar_pose
from contact_planner.execution.sim_robot import MocapModel, SimRobot, TrackBuffer, plane_to_world
from contact_planner.execution.trajectory import gait_trajectory
from contact_planner.model.simulate import simulate_trajectory
from contact_planner.planning.planner import Planner
from contact_planner.planning.request import PlanRequest


@pytest.fixture(scope="module")
def lateral():
    """The hexapod's lateral 6-switch gait as set-points (2 s of body motion) and their offline simulation."""
    pl = Planner("hexapod", grid=11)
    gait = pl.plan(PlanRequest(direction="lateral", contact_switches=6)).gait
    tr = gait_trajectory(pl.robot, gait, cycle_period_s=2.0, switch_duration_s=0.3, dt=0.02)
    ref = simulate_trajectory(pl.robot, tr.joint_names, tr.times, tr.positions)
    return pl.robot, tr, ref


def test_online_steps_reproduce_simulate_trajectory(lateral):
    robot, tr, ref = lateral
    sim = SimRobot(robot)  # default stance tolerance 2 deg: only the switches (body still) see a difference
    track = []
    for q in tr.positions:
        assert sim.update(tr.joint_names, q) == []
        track.append(sim.pose.copy())
    assert np.abs(np.array(track) - ref["pose"][::4]).max() < 1e-9  # the same core, sample by sample
    for _ in range(3):  # idle samples (a still body) leave it where it is
        sim.update(tr.joint_names, tr.positions[-1])
    assert np.array_equal(sim.pose, track[-1])
    assert abs(ref["displacement"].dy_bl) > 0.1  # the gait does move
    # the feet are where the kinematics put them, in stance as the trajectory says at its end
    assert sim.feet().shape == (6, 2) and sim.segments().shape == (3, 2, 2)
    assert (sim.stance == tr.legs_down[-1]).all()


def test_servo_resolution_changes_the_track_by_under_one_percent(lateral):
    robot, tr, ref = lateral
    tick = math.radians(300 / 1024)  # AX-12A position resolution
    sim = SimRobot(robot)
    for q in tr.positions:
        sim.update(tr.joint_names, np.round(q / tick) * tick)
    end = ref["pose"][-1]
    assert np.hypot(*(sim.pose[:2] - end[:2])) < 0.01 * np.hypot(*end[:2])
    assert abs(sim.pose[2] - end[2]) < 0.01 * abs(end[2])


def test_partial_samples_wait_for_every_joint_and_unknown_names_are_returned(lateral):
    robot, tr, _ = lateral
    sim = SimRobot(robot)
    assert sim.update(["body_joint_1", "nonsense"], [0.1, 1.0]) == ["nonsense"]
    assert sim.samples == 0 and (sim.pose == 0).all()
    sim.update(tr.joint_names, tr.positions[0])
    assert sim.samples == 1
    with pytest.raises(ValueError):
        SimRobot(robot, stance_tol_rad=0.0)


@pytest.mark.parametrize("up", ["z", "y"])
def test_mocap_model_noise_latency_and_seeded_dropouts(up):
    clean = MocapModel(up=up, latency_s=0.05)
    for k in range(12):
        clean.capture(k / 120, (0.1 * k, -0.2, 0.3))
    got = clean.due(11.5 / 120)
    assert len(got) == 6  # frames 0..5: older than the latency
    for stamp, pos, quat in got:
        k = round(stamp * 120)
        assert planar_pose(pos, quat, up) == pytest.approx((0.1 * k, -0.2, 0.3))
    runs = []
    for _ in range(2):
        m = MocapModel(up=up, noise_m=0.001, dropout_rate_hz=0.5, dropout_s=0.2, seed=7)
        for k in range(120 * 60):
            m.capture(k / 120, (0.0, 0.0, 0.0))
        runs.append(m.due(math.inf))
    assert [s for s, _, _ in runs[0]] == [s for s, _, _ in runs[1]]  # seeded
    stamps = np.array([s for s, _, _ in runs[0]])
    gaps = np.diff(stamps)[np.diff(stamps) > 0.1]
    assert 10 <= len(gaps) <= 60 and np.all(gaps > 0.19)  # about 30 dropouts of 0.2 s in a minute
    xy = np.array([planar_pose(p, q, up)[:2] for _, p, q in runs[0]])
    assert np.std(xy) == pytest.approx(0.001, rel=0.1)
    with pytest.raises(ValueError):
        MocapModel(up="x")
    assert plane_to_world([[1.0, 2.0]], up, 0.5).tolist() == ([[1.0, 2.0, 0.5]] if up == "z" else [[2.0, 0.5, 1.0]])


def _distance_to_track(pts: np.ndarray, track: np.ndarray) -> np.ndarray:
    """Largest of position (m) and heading (rad) distance of each pose in pts (n, 3) to the polyline track (m, 3)."""
    a, b = track[:-1], track[1:]
    d = b - a
    w = np.einsum("nmk,mk->nm", pts[:, None, :] - a[None], d) / np.maximum((d * d).sum(-1), 1e-300)
    near = a[None] + np.clip(w, 0, 1)[..., None] * d[None]
    return np.abs(pts[:, None, :] - near).max(-1).min(-1)


def test_timed_track_interpolates_between_steps_and_holds_after_the_last(lateral):
    robot, tr, ref = lateral
    sim = SimRobot(robot)
    buf = TrackBuffer(sim.pose)
    t = 100.0 + tr.times
    for k in range(0, len(t), 7):  # batches of 7 samples
        buf.extend(sim.advance([(t[i], tr.joint_names, tr.positions[i]) for i in range(k, min(k + 7, len(t)))]))
    assert np.abs(sim.pose - ref["pose"][-1]).max() < 1e-9
    probe = np.linspace(t[0] - 1, t[-1] + 1, 997)
    poses = np.array([buf.pose_at(x) for x in probe])
    assert _distance_to_track(poses, ref["pose"]).max() < 1e-9
    assert np.abs(poses[-1] - ref["pose"][-1]).max() < 1e-12 and np.abs(poses[0]).max() == 0
    # the pose moves with the body joints: still at set-points where the shape is still
    i = int(np.argmax(np.abs(np.diff(tr.positions[:, :2], axis=0)).sum(-1) > 0))  # first moving interval
    assert np.abs(buf.pose_at(t[i]) - buf.pose_at(t[0])).max() < 1e-12
    assert np.abs(buf.pose_at(t[i + 1]) - buf.pose_at(t[i])).max() > 1e-6


# -- the node, as installed, over the real rclpy (private ROS domain from conftest) ------------------------------


def test_sim_robot_node_track_matches_simulate_trajectory_in_both_up_axes(lateral, ros_function, start_node):
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
    from sensor_msgs.msg import JointState
    from visualization_msgs.msg import MarkerArray

    robot, tr, ref = lateral
    ros = ros_function
    poses = {"z": [], "y": []}
    markers = []
    for up in poses:
        ros.node.create_subscription(PoseStamped, f"/vrpn_mocap/sim_{up}/pose",
                                     lambda m, up=up: poses[up].append(m), qos_profile_sensor_data)
    ros.node.create_subscription(MarkerArray, "/sim_robot_z/markers", markers.append, 5)
    pub = ros.node.create_publisher(JointState, "joint_states",
                                    QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    procs = [start_node("sim_robot_node", {"rigid_body": f"sim_{up}", "up_axis": up, "height_m": 0.04,
                                           "engine": "quasistatic"},
                        client=ros, topic=f"/vrpn_mocap/sim_{up}/pose", log_name=f"sim_robot_node_{up}",
                        extra_args=("-r", f"__node:=sim_robot_{up}"))
             for up in poses]
    ros.wait_until(lambda: pub.get_subscription_count() >= 2, 30, "both nodes' joint_states subscriptions")
    ros.wait_until(lambda: all(poses.values()), 10, "poses from both nodes")
    for q in tr.positions:  # the set-points as joint states, in order (reliable, deep queues)
        pub.publish(JointState(name=tr.joint_names, position=[float(v) for v in q]))
        time.sleep(0.01)
    end = ref["pose"][-1]
    for up, got in poses.items():
        def final(got=got, up=up):
            p = got[-1].pose
            u, v, th = planar_pose((p.position.x, p.position.y, p.position.z),
                                   (p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w), up)
            return np.hypot(u - end[0], v - end[1]) < 1e-9 and abs(th - end[2]) < 1e-9
        ros.wait_until(final, 60, f"the {up}-up node's pose at the trajectory's end")
        msgs = list(got)
        assert len({m.header.frame_id for m in msgs}) == 1 and msgs[0].header.frame_id == "world"
        assert {round(m.pose.position.z if up == "z" else m.pose.position.y, 9) for m in msgs} == {0.04}
        track = np.array([planar_pose((m.pose.position.x, m.pose.position.y, m.pose.position.z),
                                      (m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z,
                                       m.pose.orientation.w), up) for m in msgs])
        # every published pose lies on the offline simulation's track (frames interpolate between its steps)
        assert _distance_to_track(track, ref["pose"]).max() < 1e-9
        stamps = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in msgs])
        assert np.all(np.diff(stamps) > 0) and 40 < 1 / np.median(np.diff(stamps)) < 200  # 120 Hz nominal
    ros.wait_until(lambda: markers and len(markers[-1].markers) == 3, 10, "markers with the track")
    ns = {m.ns: m for m in markers[-1].markers}
    assert len(ns["segments"].points) == 2 * robot.n_segments and len(ns["feet"].colors) == len(robot.legs)
    assert all(p.alive() for p in procs)


def test_mock_driver_sim_robot_and_evaluation_measure_what_the_offline_simulation_predicts(
        lateral, ros_function, start_node):
    """The chain without the planner: driver (in-memory servos) -> joint_states -> sim robot -> mocap pose ->
    evaluation, cycles cut by the driver's STARTED and a GaitPlan. Servo lag and 10 Hz feedback are in the
    measurement, so it agrees with the set-points' offline simulation only approximately (measured on the hexapod's
    lateral gait over four runs: lateral +5 to +10 %, rotation within 5 %); the bound here is 15 %."""
    from trajectory_msgs.msg import JointTrajectory

    from contact_planner.ros.messages import gait_plan_qos
    from contact_planner_interfaces.msg import CycleDisplacement, ExecutionStatus, GaitPlan
    from hexapod_driver.trajectory_msg import to_msg

    robot, tr1, ref = lateral
    per_cycle = ref["displacement"]
    ros = ros_function
    cycles, status = [], []
    ros.node.create_subscription(CycleDisplacement, "gait_evaluation", cycles.append, 50)
    ros.node.create_subscription(ExecutionStatus, "execution_status", status.append, 50)
    plan_pub = ros.node.create_publisher(GaitPlan, "planned_gait", gait_plan_qos())
    traj_pub = ros.node.create_publisher(JointTrajectory, "joint_trajectory", 10)
    start_node("driver_node", {"mock": True}, client=ros, topic="joint_states")
    start_node("sim_robot_node", {"engine": "quasistatic"}, client=ros, topic="/vrpn_mocap/hexapod/pose")
    # the simulated capture arrives late when this machine is overloaded (the stepping needs about a fifth of a
    # core): its stamps stay right, so the evaluation may accept old stamps here
    start_node("evaluation_node", {"max_clock_offset_s": 10.0}, client=ros, topic="gait_evaluation")
    ros.wait_until(lambda: traj_pub.get_subscription_count() > 0 and plan_pub.get_subscription_count() > 0, 30,
                   "the driver's and the evaluation's subscriptions")
    # two cycles: the one-cycle set-points twice (they end where they start), at half speed (4 s of body motion
    # per cycle, as the planner's default: at 2 s the servos' speed limit lags the body joints, +19 % rotation)
    n = 2
    t1 = 2.0 * tr1.times
    period = float(t1[-1])
    times = np.concatenate([t1, t1[1:] + period])
    positions = np.vstack([tr1.positions, tr1.positions[1:]])
    stamp = (4242, 17)
    gid = "4242.000000017"
    pred = [CycleDisplacement(predicted_dx_bl=0.0, predicted_dy_bl=0.3, predicted_dtheta_rad=-0.7) for _ in range(n)]
    plan_pub.publish(GaitPlan(gait_id=gid, robot="hexapod", body_length_m=robot.body_length, predicted=pred,
                              cycle_start_s=[period * k for k in range(n + 1)]))
    time.sleep(0.5)
    traj_pub.publish(to_msg(tr1.joint_names, times, positions, stamp=stamp))
    ros.wait_until(lambda: len(cycles) >= n, 60, f"{n} measured cycles; status {[s.state for s in status]}")
    states = [s.state for s in status if s.trajectory_id == gid]
    assert ExecutionStatus.STARTED in states and ExecutionStatus.FINISHED in states
    time.sleep(1.0)
    assert [c.cycle_index for c in cycles] == list(range(n)) and all(c.gait_id == gid for c in cycles)
    for c in cycles:
        assert c.valid, c.reason
        assert c.predicted_dy_bl == 0.3
        assert c.dy_bl == pytest.approx(per_cycle.dy_bl, rel=0.15)
        assert c.dtheta_rad == pytest.approx(per_cycle.dtheta_rad, rel=0.15)
