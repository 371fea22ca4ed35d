"""Faults injected into the closed loop (real driver on the emulated bus, simulated robot and capture, evaluation,
executor): a node killed or stopped mid-goal never yields a result that claims what was not measured.

Each test starts its own chain (the executor, whose atlas is loaded once, is kept for the module) and kills
or stops one process in the middle of a goal; the figures are printed (pytest -s).
"""

import os
import signal
import subprocess
import threading
import time

import pytest
from rclpy.action import ActionClient
from rclpy.qos import qos_profile_sensor_data
from ros_support import NODE_DIR, NodeProcess
from sensor_msgs.msg import JointState

from contact_planner.ros.closed_loop import SINGLE_THREADED_MATH, in_spin
from contact_planner_interfaces.action import ExecuteGait
from contact_planner_interfaces.msg import CycleDisplacement
from hexapod_driver.config import load_driver_config
from hexapod_driver.emulator import SIM_NODE_PARAMS

POSE = "/vrpn_mocap/hexapod/pose"
GOAL = dict(robot="hexapod", direction="lateral", contact_switches=4, cycles=4, cycle_period_s=3.0,
            switch_duration_s=0.3)
ENV = SINGLE_THREADED_MATH


@pytest.fixture(scope="module")
def executor(ros, start_node_module):
    client = ActionClient(ros.node, ExecuteGait, "execute_gait")
    client.spin_executor = ros.executor
    start_node_module("executor_node", {"grid": 11, "robots": ["hexapod"]}, ready=client.server_is_ready,
                      timeout=120, env=ENV, log_name="executor_node_faults")
    return client


@pytest.fixture
def chain(ros, executor, tmp_path):
    """Emulator, driver, simulated robot and evaluation, started for one test and always stopped."""
    link = tmp_path / "ax12"
    ids = ",".join(str(c.servo_id) for c in load_driver_config("hexapod").joints)
    emu = subprocess.Popen([str(NODE_DIR / "contact-planner"), "emulate-bus", "--ids", ids, "--link", str(link)],
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL)
    procs: dict[str, NodeProcess] = {}
    try:
        deadline = time.monotonic() + 30
        while not link.exists():
            assert emu.poll() is None and time.monotonic() < deadline, "the emulated bus did not start"
            time.sleep(0.05)
        procs["driver"] = NodeProcess("driver_node", {"port": str(link), **SIM_NODE_PARAMS["driver_node"]},
                                      log_name="driver_node_faults").start(ros, topic="joint_states")
        # the simulated robot on joint_states (MuJoCo): killing it must not stop the bus
        procs["sim"] = NodeProcess("sim_robot_node", {"robot": "hexapod", "pose_topic": POSE,
                                                      **SIM_NODE_PARAMS["sim_robot_node"]},
                                   env=ENV, log_name="sim_robot_node_faults").start(ros, topic=POSE)
        ev = {"robot": "hexapod", "pose_topic": POSE, **SIM_NODE_PARAMS["evaluation_node"]}
        procs["evaluation"] = NodeProcess("evaluation_node", ev, env=ENV, log_name="evaluation_node_faults").start(
            ros, topic="gait_evaluation")
        yield executor, procs
    finally:
        for name in ("evaluation", "sim", "driver"):
            if name in procs:
                procs[name].send_signal(signal.SIGCONT)
                procs[name].stop()
        emu.terminate()
        try:
            emu.wait(10)
        except subprocess.TimeoutExpired:
            emu.kill()
            emu.wait()


def run_goal(client, fault, after_cycles: int = 1, timeout: float = 120.0, cycles: int = GOAL["cycles"]):
    """Send GOAL (of `cycles` cycles), call fault() once `after_cycles` cycles were reported; (result, feedback, s
    from fault to result)."""
    feedback, got = [], threading.Event()

    def on_fb(msg):
        feedback.append(msg.feedback)
        got.set()

    goal = ExecuteGait.Goal(**{**GOAL, "cycles": cycles})
    fut = in_spin(client.spin_executor, client.send_goal_async, goal, feedback_callback=on_fb)
    done = threading.Event()
    fut.add_done_callback(lambda _f: done.set())
    assert done.wait(60.0) and fut.result().accepted
    rfut = in_spin(client.spin_executor, fut.result().get_result_async)
    deadline = time.monotonic() + timeout
    while len([f for f in feedback if f.state in ("running", "finished")]) < after_cycles:
        assert not rfut.done(), f"answered before a cycle ran: {rfut.result().result.message!r}, feedback " \
                                f"{[f.state for f in feedback]}"
        assert time.monotonic() < deadline, [f.state for f in feedback]
        got.wait(0.1)
        got.clear()
    t_fault = time.monotonic()
    fault()
    done2 = threading.Event()
    rfut.add_done_callback(lambda _f: done2.set())
    assert done2.wait(timeout), "no result"
    return rfut.result().result, feedback, time.monotonic() - t_fault


def _capture_stops(feedback):
    return [f.state for f in feedback if f.state.startswith("capture stopped")]


def test_sim_robot_killed_mid_goal_fails_with_the_invalid_cycles_counted(chain):
    client, procs = chain
    r, feedback, took = run_goal(client, lambda: procs["sim"].proc.kill(), cycles=3)  # cycle 3 begins without poses
    print(f"\nsim_robot_node SIGKILL: {r.message} ({took:.1f} s)")
    assert not r.success and "invalid" in r.message and "1 valid" in r.message, r.message
    assert _capture_stops(feedback), [f.state for f in feedback]


def test_evaluation_killed_mid_goal_fails_and_feedback_says_the_capture_stopped(chain):
    client, procs = chain
    r, feedback, took = run_goal(client, lambda: procs["evaluation"].proc.kill(), cycles=2)
    print(f"\nevaluation_node SIGKILL: {r.message} ({took:.1f} s)")
    assert not r.success and "not reported" in r.message, r.message
    stops = _capture_stops(feedback)
    assert stops, [f.state for f in feedback]


def test_driver_killed_mid_gait_aborts_within_about_a_second_and_later_cycles_are_invalid(chain, ros):
    client, procs = chain
    later: list[CycleDisplacement] = []
    t_kill = []

    def on_cycle(m):
        if t_kill and m.cycle_index >= 1:
            later.append(m)
    sub = ros.node.create_subscription(CycleDisplacement, "gait_evaluation", on_cycle, 50)

    def kill():
        t_kill.append(time.monotonic())
        procs["driver"].proc.kill()
    try:
        r, feedback, took = run_goal(client, kill)
        print(f"\ndriver_node SIGKILL: {r.message} ({took:.1f} s)")
        assert not r.success and "the driver stopped reporting" in r.message, r.message
        assert took < 1.0 + 1.5, f"answered {took:.1f} s after the kill"
        time.sleep(4.0)  # the evaluation reports the cycles that began after the kill once they are given up
        assert later and not any(m.valid for m in later), [(m.cycle_index, m.valid, m.reason) for m in later]
        print("  later cycles: " + "; ".join(f"{m.cycle_index}: {m.reason}" for m in later))
    finally:
        ros.node.destroy_subscription(sub)


def test_driver_terminated_mid_gait_names_the_reason(chain):
    client, procs = chain
    r, feedback, took = run_goal(client, lambda: procs["driver"].send_signal(signal.SIGTERM))
    print(f"\ndriver_node SIGTERM: {r.message} ({took:.1f} s)")
    assert not r.success and ("shut" in r.message or "stopped reporting" in r.message), r.message
    assert "did not start the trajectory" not in r.message and took < 8.0


def test_driver_stalled_mid_gait_aborts_and_the_robot_stops_when_it_resumes(chain, ros):
    client, procs = chain
    joints: list[JointState] = []
    sub = ros.node.create_subscription(JointState, "joint_states", joints.append, qos_profile_sensor_data)
    pid = procs["driver"].proc.pid
    try:
        r, feedback, took = run_goal(client, lambda: os.kill(pid, signal.SIGSTOP))
        print(f"\ndriver_node SIGSTOP: {r.message} ({took:.1f} s)")
        assert not r.success and "the driver stopped reporting" in r.message, r.message
        assert took < 1.0 + 1.5, f"answered {took:.1f} s after the stall"
        os.kill(pid, signal.SIGCONT)
        time.sleep(3.0)  # the queued empty trajectory stops it; after its ramp the driver holds
        n = len(joints)
        time.sleep(1.0)
        still = [list(m.position) for m in joints[n:]]
        assert len(still) >= 3 and max(abs(a - b) for a, b in zip(still[0], still[-1], strict=True)) < 0.01
    finally:
        os.kill(pid, signal.SIGCONT)
        ros.node.destroy_subscription(sub)
