"""Evaluation of mocap poses: planar projection (z-up and y-up), runs cut into cycles, flagged cycles, the node."""

import math
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from contact_planner.core.se2 import exp_steps
from contact_planner.execution.evaluation import (
    EvaluationLimits,
    RunEvaluator,
    mean_valid,
    planar_pose,
    spatial_pose,
)


def _quat_about(axis, angle):
    a = np.asarray(axis, float)
    return (*(a * math.sin(angle / 2)), math.cos(angle / 2))


def test_planar_pose_for_both_up_axes():
    u, v, yaw = planar_pose((1.0, 2.0, 0.3), _quat_about((0, 0, 1), 0.4), "z")
    assert (u, v) == (1.0, 2.0) and yaw == pytest.approx(0.4)
    # y-up (Motive): the ground plane is (z, x); with the identity orientation the body's x axis is world x,
    # which is the plane's left axis, so the heading is +pi/2
    u, v, yaw = planar_pose((1.0, 0.3, 2.0), _quat_about((0, 1, 0), 0.0), "y")
    assert (u, v) == (2.0, 1.0) and yaw == pytest.approx(math.pi / 2)
    with pytest.raises(ValueError):
        planar_pose((0, 0, 0), (0, 0, 0, 0), "z")
    with pytest.raises(ValueError):
        planar_pose((0, 0, 0), (0, 0, 0, 1), "x")


@pytest.mark.parametrize("up", ["z", "y"])
def test_spatial_pose_inverts_planar_pose(up):
    rng = np.random.default_rng(3)
    for u, v, yaw in rng.uniform(-3, 3, (20, 3)):
        pos, q = spatial_pose(u, v, yaw, up, height=0.07)
        assert pos[{"z": 2, "y": 1}[up]] == 0.07 and np.linalg.norm(q) == pytest.approx(1.0)
        back = planar_pose(pos, q, up)
        assert back[:2] == pytest.approx((u, v)) and math.remainder(back[2] - yaw, 2 * math.pi) == pytest.approx(0)


# A synthetic run: constant body twist XI (m/s, rad/s), 1 s cycles, 120 Hz poses starting before the run.
XI = np.array([0.03, 0.012, 0.05])
BL = 0.3
T0 = 100.0  # driver start stamp
HEADING0 = 0.7
TRUTH = exp_steps(XI[None], np.array([1.0]))[0]  # per cycle, cycle-start body frame


def _truth_pose(t):
    """World (u, v, yaw) at time t (s), the run starting at T0 at the origin with heading HEADING0."""
    d = exp_steps(XI[None], np.array([t - T0]))[0]
    c, s = math.cos(HEADING0), math.sin(HEADING0)
    return 1.0 + c * d[0] - s * d[1], -2.0 + s * d[0] + c * d[1], HEADING0 + d[2]


def _feed(ev, stamps, alter=None, up="z"):
    """Feed poses at stamps (alter(k, t, pos, quat) -> (t, pos, quat) or None to drop); returns reports."""
    out = []
    for k, t in enumerate(stamps):
        pos, q = spatial_pose(*_truth_pose(t), up, height=0.05)
        item = (t, pos, q) if alter is None else alter(k, t, pos, q)
        if item is not None:
            out += ev.add_pose(*item)[0]
    return out


def _stamps(t_from, t_to, rate=120.0):
    return t_from + np.arange(int((t_to - t_from) * rate)) / rate


def test_clean_run_reports_every_cycle_in_the_cycle_start_frame_and_nothing_after_the_end():
    ev = RunEvaluator(BL)
    reports = _feed(ev, _stamps(T0 - 1.0, T0 + 0.05))  # poses before the start stamp, then the driver says STARTED
    pred = [(0.1, 0.04, 0.05)] * 5
    reports += ev.start_run("g1", T0, np.arange(6.0), pred)
    reports += _feed(ev, _stamps(T0 + 0.05, T0 + 9.0))  # the mocap keeps streaming after the run's end
    reports += ev.stop_run("g1")  # FINISHED
    reports += ev.tick(T0 + 20)
    assert [r.index for r in reports] == [0, 1, 2, 3, 4]
    for r in reports:
        assert r.valid and r.reason == ""
        assert (r.dx_bl, r.dy_bl, r.dtheta_rad) == pytest.approx((TRUTH[0] / BL, TRUTH[1] / BL, TRUTH[2]), abs=1e-6)
        assert r.predicted == pred[r.index] and r.end - r.start == pytest.approx(1.0)
    assert mean_valid(reports)["dx_bl"] == pytest.approx(TRUTH[0] / BL, abs=1e-6)


@pytest.mark.parametrize("up", ["z", "y"])
def test_dropout_nan_jump_and_out_of_order_flag_exactly_their_cycles(up):
    limits = EvaluationLimits(max_gap_s=0.1, max_jump_m=0.05)
    ev = RunEvaluator(BL, up=up, limits=limits)
    ev.start_run("g", T0, np.arange(10.0))  # 9 cycles
    stamps = _stamps(T0 - 0.5, T0 + 9.5)
    nan_k, jump_k, late_k = np.searchsorted(stamps, T0 + np.array([3.5, 5.5, 6.5]))
    # one NaN pose in cycle 3, one 10 m outlier in cycle 5, one pose stamped before its predecessor in cycle 6

    def alter(k, t, pos, q):
        rel = t - T0
        if 1.3 <= rel < 1.6:  # a 0.3 s dropout in cycle 1
            return None
        if k == nan_k:
            return t, (math.nan, pos[1], pos[2]), q
        if k == jump_k:
            return t, (pos[0] + 10.0, pos[1], pos[2] + 10.0), q
        if k == late_k:
            return t - 0.02, pos, q
        return t, pos, q

    reports = _feed(ev, stamps, alter, up)
    assert [r.index for r in reports] == list(range(9))
    flagged = {r.index: r.reason for r in reports if not r.valid}
    assert sorted(flagged) == [1, 3, 5, 6], flagged
    assert "gap of 0.30" in flagged[1] and "NaN" in flagged[3] and "jump" in flagged[5]
    assert "out-of-order" in flagged[6]
    for r in reports:
        if r.valid:
            assert (r.dx_bl, r.dy_bl, r.dtheta_rad) == pytest.approx(
                (TRUTH[0] / BL, TRUTH[1] / BL, TRUTH[2]), abs=1e-6)
    assert mean_valid(reports)["cycles"] == 5


@settings(max_examples=40, deadline=None)
@given(faults=st.lists(st.sampled_from(["gap", "nan", "jump", "late", None]), min_size=3, max_size=8),
       where=st.floats(0.2, 0.8), rate=st.sampled_from([60.0, 120.0, 240.0]))
def test_faults_flag_exactly_their_cycles(faults, where, rate):
    """Any mix of faults, one per cycle at a random place inside it: exactly the faulty cycles are invalid."""
    ev = RunEvaluator(BL, limits=EvaluationLimits(max_gap_s=0.1))
    ev.start_run("g", T0, np.arange(len(faults) + 1.0))
    stamps = _stamps(T0 - 0.5, T0 + len(faults) + 0.5, rate)
    at = {int(np.searchsorted(stamps, T0 + k + where)): f for k, f in enumerate(faults) if f}

    def alter(k, t, pos, q):
        rel = t - T0
        if 0 <= rel < len(faults) and faults[int(rel)] == "gap" and int(rel) + where <= rel < int(rel) + where + 0.15:
            return None
        kind = at.get(k)
        if kind == "nan":
            return t, (pos[0], math.nan, pos[2]), q
        if kind == "jump":
            return t, (pos[0] + 0.5, pos[1], pos[2]), q
        if kind == "late":
            return t - 1.5 / rate, pos, q
        return t, pos, q

    reports = _feed(ev, stamps, alter) + ev.tick(T0 + len(faults) + 5)
    assert [r.index for r in reports] == list(range(len(faults)))
    assert [not r.valid for r in reports] == [f is not None for f in faults], [r.reason for r in reports]
    for r in reports:
        if r.valid:
            assert r.dx_bl == pytest.approx(TRUTH[0] / BL, abs=1e-6)


def test_outlier_at_a_cycle_boundary_flags_both_cycles_it_touches():
    ev = RunEvaluator(BL)
    ev.start_run("g", T0, np.arange(5.0))
    stamps = _stamps(T0 - 0.5, T0 + 4.5)
    k_out = int(np.argmin(np.abs(stamps - (T0 + 2.0))))  # the pose at the boundary between cycles 1 and 2
    reports = _feed(ev, stamps, lambda k, t, p, q: (t, (p[0] + 10, p[1], p[2]), q) if k == k_out else (t, p, q))
    assert [r.valid for r in reports] == [True, False, False, True]
    assert all(abs(r.dx_bl) < 1 for r in reports[:1] + reports[3:])


def test_silent_mocap_still_reports_each_cycle_invalid():
    ev = RunEvaluator(BL)
    _feed(ev, _stamps(T0 - 0.5, T0 + 1.5))  # the mocap falls silent in cycle 1
    ev.start_run("g", T0, np.arange(5.0))
    reports = []
    for now in np.arange(T0, T0 + 6.0, 0.1):
        reports += ev.tick(now)
    assert [r.index for r in reports] == [0, 1, 2, 3]
    assert reports[0].valid and not any(r.valid for r in reports[1:])
    assert "gap" in reports[1].reason
    assert all("no motion-capture poses" in r.reason and math.isnan(r.dx_bl) for r in reports[2:])


@pytest.mark.parametrize("lag", [0.0, 0.8, 2.5])
def test_a_late_stream_is_waited_for_and_a_stopped_one_is_not(lag):
    """Poses delivered `lag` s after their stamps (a loaded machine, a slow mocap link), ticks every 0.1 s:
    every cycle is valid and reported when its last pose arrives, not settle_s after its end; when the
    stream stops, the rest is reported settle_s after the last arrival; a stream later than
    max_clock_offset_s is not waited for beyond it."""
    limits = EvaluationLimits(settle_s=0.5, max_clock_offset_s=3.0)
    ev = RunEvaluator(BL, limits=limits)
    ev.start_run("g", T0, np.arange(7.0))
    stamps = _stamps(T0 - 3.0, T0 + 4.2)  # streaming before the run starts; the capture stops in cycle 4
    reports, when = [], {}
    next_tick = T0
    for t in stamps:
        now = t + lag
        while next_tick <= now:
            for r in ev.tick(next_tick):
                reports.append(r)
                when[r.index] = next_tick
            next_tick += 0.1
        pos, q = spatial_pose(*_truth_pose(t), "z")
        for r in ev.add_pose(t, pos, q, now=now)[0]:
            reports.append(r)
            when[r.index] = now
    for _ in range(100):
        for r in ev.tick(next_tick):
            reports.append(r)
            when[r.index] = next_tick
        next_tick += 0.1
    assert [r.index for r in reports] == list(range(6))
    assert [r.valid for r in reports] == [True] * 4 + [False] * 2, [r.reason for r in reports]
    for k in range(4):
        assert when[k] == pytest.approx(T0 + k + 1 + lag, abs=0.01)
    silent_at = T0 + 4.2 + lag + limits.settle_s  # the stream stopped: the open cycles are given up then
    assert when[4] == pytest.approx(max(silent_at, T0 + 5 + limits.settle_s), abs=0.11)
    assert "gap" in reports[4].reason and "no motion-capture poses" in reports[5].reason


def test_a_stream_that_arrives_but_never_reaches_the_end_is_given_up_at_the_clock_window():
    limits = EvaluationLimits(settle_s=0.5, max_clock_offset_s=2.0)
    ev = RunEvaluator(BL, limits=limits)
    ev.start_run("g", T0, np.arange(3.0))
    pos, q = spatial_pose(*_truth_pose(T0), "z")
    # a capture that repeats one stamp (inside the clock window): poses keep arriving, none reaches the end
    for now in np.arange(T0 + 0.9, T0 + 2.85, 0.05):
        ev.add_pose(T0 + 0.9, pos, q, now=now)
    assert ev.tick(T0 + 2.45) == []  # cycle 0 ended at T0 + 1 and poses still arrive: waited for
    out = ev.tick(T0 + 3.01)  # end + max_clock_offset_s: no pose inside the window can reach the end any more
    assert [r.index for r in out] == [0] and not out[0].valid and ev.rejected["order"] > 30


def test_stop_mid_run_reports_the_partial_cycle_invalid_and_no_later_ones():
    ev = RunEvaluator(BL)
    ev.start_run("g", T0, np.arange(6.0))
    reports = _feed(ev, _stamps(T0 - 0.5, T0 + 2.5))
    reports += ev.stop_run("other", T0 + 2.5, "not this run")  # another trajectory's status: ignored
    reports += ev.stop_run("g", T0 + 2.5, "stopped")
    reports += _feed(ev, _stamps(T0 + 2.5, T0 + 8.0))
    reports += ev.tick(T0 + 20)
    assert [(r.index, r.valid) for r in reports] == [(0, True), (1, True), (2, False)]
    assert "run ended 0.50 s into the cycle (stopped)" in reports[2].reason
    assert reports[2].dx_bl == pytest.approx(exp_steps(XI[None], np.array([0.5]))[0][0] / BL, abs=1e-6)
    assert ev.run is None


def test_far_stamps_are_rejected_and_work_per_pose_is_bounded():
    ev = RunEvaluator(BL, limits=EvaluationLimits(max_clock_offset_s=1.0))
    ev.start_run("g", T0, np.arange(6.0))
    pos, q = spatial_pose(*_truth_pose(T0), "z")
    reports, why = ev.add_pose(T0 + 1e6, pos, q, now=T0)
    assert reports == [] and "from the node's clock" in why
    reports, why = ev.add_pose(T0 - 100, pos, q, now=T0)  # a mocap clock 100 s behind
    assert reports == [] and why and ev.rejected["clock"] == 2
    # without a clock the far pose is used, and it completes at most the run's 5 cycles, all invalid
    reports, why = ev.add_pose(T0 + 1e6, pos, q)
    assert why == "" and len(reports) == 5 and not any(r.valid for r in reports)
    assert ev.add_pose(T0 + 2e6, pos, q)[0] == []  # no run: no reports


def test_a_new_run_ends_the_previous_one():
    ev = RunEvaluator(BL)
    ev.start_run("a", T0, np.arange(4.0))
    reports = _feed(ev, _stamps(T0 - 0.5, T0 + 1.5))
    reports += ev.start_run("b", T0 + 1.5, [0.0, 1.0])
    assert [(r.gait_id, r.index, r.valid) for r in reports] == [("a", 0, True), ("a", 1, False)]
    assert "replaced by b" in reports[1].reason
    with pytest.raises(ValueError):
        ev.start_run("c", T0, [0.0, 0.0])
    with pytest.raises(ValueError):
        ev.start_run("c", T0, [0.0, 1.0, 2.0], predicted=[(0, 0, 0)])


def test_cycles_without_servo_motion_or_joint_states_are_invalid_once_joint_states_were_heard():
    """A driver killed mid-gait: the capture still streams a robot standing still (valid zero cycles before)."""
    def run(joints):
        ev = RunEvaluator(BL, min_servo_motion_rad=0.02)
        ev.start_run("g", T0, np.arange(0.0, 9.0, 2.0))  # 4 cycles of 2 s
        out = []
        for t in _stamps(T0 - 0.5, T0 + 8.5):
            q = joints(t)
            if q is not None and round(t * 120) % 12 == 0:  # 10 Hz joint states
                ev.add_joints(t, q)
            pos, quat = spatial_pose(*_truth_pose(t), "z", height=0.05)
            out += ev.add_pose(t, pos, quat)[0]
        return out + ev.stop_run("g") + ev.tick(T0 + 20)

    def joints(t):  # cycle 0 moves, cycle 1 holds still (frozen servos), the driver is silent from 4.5 s into the run
        rel = t - T0
        if rel < 2.0 or 4.0 <= rel < 4.5:
            return [0.3 * math.sin(math.pi * rel), 0.1]
        return [0.0, 0.1] if rel < 4.0 else None

    reports = run(joints)
    assert [r.valid for r in reports] == [True, False, False, False], [r.reason for r in reports]
    assert "no servo motion" in reports[1].reason and "no joint_states" in reports[3].reason
    assert "joint_states stopped for 1.6" in reports[2].reason  # it moved, then the driver went silent
    assert all(r.valid for r in run(lambda t: None))  # never heard: no check (a capture without a driver)
    with pytest.raises(ValueError):
        RunEvaluator(BL, min_servo_motion_rad=-1.0)


# -- the node, as installed, over the real rclpy (private ROS domain from conftest) ------------------------------


def test_evaluation_node_flags_exactly_the_bad_cycles_of_a_run(ros_function, start_node):
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from contact_planner.ros.evaluation_node import to_time
    from contact_planner.ros.messages import gait_plan_qos
    from contact_planner_interfaces.msg import CycleDisplacement, ExecutionStatus, GaitPlan

    ros = ros_function
    node = ros.node
    reports = []
    node.create_subscription(CycleDisplacement, "gait_evaluation", reports.append, 50)
    best_effort = QoSProfile(depth=200, reliability=ReliabilityPolicy.BEST_EFFORT)  # as a mocap driver
    pose_pub = node.create_publisher(PoseStamped, "/mocap/pose", best_effort)
    plan_pub = node.create_publisher(GaitPlan, "planned_gait", gait_plan_qos())
    status_pub = node.create_publisher(ExecutionStatus, "execution_status", 10)
    # settle_s 2: a stall of this test process (the publisher) up to 2 s is not taken for a silent capture
    proc = start_node("evaluation_node", {"pose_topic": "/mocap/pose", "max_gap_s": 0.2, "max_clock_offset_s": 5.0,
                                          "settle_s": 2.0},
                      client=ros, topic="gait_evaluation")
    ros.wait_until(lambda: min(p.get_subscription_count() for p in (pose_pub, plan_pub, status_pub)) > 0, 30,
                   "the evaluation node's subscriptions")
    gid = "1234.000000001"
    cycle, n_cycles, speed, bl = 0.5, 6, 0.3, 0.3  # 0.15 m = 0.5 BL per cycle along the start heading
    pred = [CycleDisplacement(predicted_dx_bl=0.4 + 0.01 * k, predicted_dy_bl=-0.1, predicted_dtheta_rad=0.02)
            for k in range(n_cycles)]
    plan_pub.publish(GaitPlan(gait_id=gid, robot="hexapod", body_length_m=bl, predicted=pred,
                              cycle_start_s=[cycle * k for k in range(n_cycles + 1)]))
    time.sleep(0.5)
    t_clock = node.get_clock().now().nanoseconds * 1e-9 + 0.2
    t_wall = time.monotonic() + 0.2
    start = t_clock + 0.5  # the run starts 0.5 s into the stream
    dt = 0.01
    special = {round((start + cycle * (k + 0.5)) / dt): kind for k, kind in
               ((2, "nan"), (3, "jump"), (4, "late"))}
    status = ExecutionStatus(trajectory_id=gid, start_stamp=to_time(start), duration_s=cycle * n_cycles)
    sent_start = sent_end = False
    for k in range(int(4.5 / dt)):  # stamps on a fixed schedule; published when the wall clock gets there
        stamp = t_clock + k * dt
        while time.monotonic() < t_wall + k * dt:
            time.sleep(0.002)
        if not sent_start and stamp >= start:
            status.state, status.header.stamp = ExecutionStatus.STARTED, to_time(stamp)
            status_pub.publish(status)
            sent_start = True
        if not sent_end and stamp >= start + cycle * n_cycles:
            status.state, status.header.stamp = ExecutionStatus.FINISHED, to_time(stamp)
            status_pub.publish(status)
            sent_end = True
        if start + cycle * 1.3 <= stamp < start + cycle * 1.3 + 0.3:  # a 0.3 s dropout in cycle 1
            continue
        msg = PoseStamped()
        msg.header.frame_id = "world"
        msg.header.stamp = to_time(stamp)
        msg.pose.position.x = speed * max(0.0, stamp - start)
        msg.pose.orientation.w = 1.0
        kind = special.get(round(stamp / dt))
        if kind == "nan":
            msg.pose.position.y = math.nan
        elif kind == "jump":
            msg.pose.position.x += 10.0
        elif kind == "late":
            msg.header.stamp = to_time(stamp - 0.015)
        pose_pub.publish(msg)
        if k == 300:  # one pose 10^6 s ahead: rejected, no reports
            far = PoseStamped()
            far.header.stamp = to_time(stamp + 1e6)
            far.pose.orientation.w = 1.0
            pose_pub.publish(far)
    deadline = time.monotonic() + 10
    while len(reports) < n_cycles and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(1.0)  # nothing more may come
    text = proc.log(100000)
    assert [r.cycle_index for r in reports] == list(range(n_cycles)), text
    flagged = {r.cycle_index: r.reason for r in reports if not r.valid}
    assert sorted(flagged) == [1, 2, 3, 4], flagged
    assert "gap" in flagged[1] and "NaN" in flagged[2] and "jump" in flagged[3]
    assert "out-of-order" in flagged[4]
    for r in reports:
        assert r.gait_id == gid and r.predicted_dx_bl == pytest.approx(0.4 + 0.01 * r.cycle_index)
        assert r.end_stamp.sec + r.end_stamp.nanosec * 1e-9 == pytest.approx(start + cycle * (r.cycle_index + 1))
        if r.valid:
            assert r.dx_bl == pytest.approx(speed * cycle / bl, abs=1e-6) and abs(r.dy_bl) < 1e-9
    assert "from the node's clock" in text
    assert proc.alive()


def test_up_axis_parameter_values():
    from contact_planner.execution.evaluation import parse_up_axis

    assert parse_up_axis("z") == "z" and parse_up_axis("Y") == "y"
    assert parse_up_axis(True) == "y"  # `-p up_axis:=y` arrives as YAML true
    with pytest.raises(ValueError):
        parse_up_axis(False)


def test_a_cycle_in_which_the_body_tilts_is_marked_tipped():
    """Tilt of the rigid body's up axis (z-up and y-up captures); still a measurement, marked tipped."""
    import math

    from contact_planner.execution.evaluation import EvaluationLimits, RunEvaluator, quaternion_product, spatial_pose
    from contact_planner.execution.sim_robot import tilt_quaternion

    for up in ("z", "y"):
        ev = RunEvaluator(0.3, up=up, limits=EvaluationLimits(max_tilt_rad=math.radians(5)))
        ev.start_run("g", 0.0, [0.0, 1.0, 2.0])
        out = []
        for k in range(201):
            t = k * 0.01
            lean = math.radians(12) * math.sin(math.pi * (t - 1.0)) if t > 1.0 else math.radians(1)
            pos, quat = spatial_pose(0.01 * t, 0.0, 0.2, up, 0.05)
            quat = quaternion_product(tilt_quaternion(math.sin(lean), 0.0, up), quat)
            out += ev.add_pose(t, pos, quat)[0]
        assert [r.valid for r in out] == [True, True]
        assert math.degrees(out[0].max_tilt_rad) == pytest.approx(1.0, abs=0.05) and not out[0].tipped
        assert math.degrees(out[1].max_tilt_rad) == pytest.approx(12.0, abs=0.1) and out[1].tipped
