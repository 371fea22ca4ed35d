"""driver_node as installed (ros2 run path), the real rclpy and dynamixel-sdk, the pty emulator."""

import math
import os
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest
import rclpy
from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from contact_planner.robot import load_robot
from hexapod_driver import ax12
from hexapod_driver.emulator import EmulatedBus

ROOT = Path(__file__).resolve().parent.parent
EXE = ROOT / "install" / "contact_planner" / "lib" / "contact_planner" / "driver_node"


class Client:
    def __init__(self):
        self.node = rclpy.create_node("driver_test_client")
        self.states: list[JointState] = []
        self.diags: list[DiagnosticArray] = []
        self.node.create_subscription(JointState, "joint_states", self.states.append, 10)
        self.node.create_subscription(DiagnosticArray, "diagnostics", self.diags.append, 10)
        self.pub = self.node.create_publisher(JointTrajectory, "joint_trajectory", 10)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def send(self, names, points):
        msg = JointTrajectory()
        msg.joint_names = names
        for t, q in points:
            pt = JointTrajectoryPoint()
            pt.positions = [float(v) for v in q]
            pt.time_from_start = Duration(sec=int(t), nanosec=int(round((t % 1) * 1e9)))
            msg.points.append(pt)
        self.pub.publish(msg)

    def wait(self, cond, timeout, what):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if cond():
                return
            time.sleep(0.05)
        raise AssertionError(f"timed out waiting for {what}")


def _diag(client, joint):
    for arr in reversed(client.diags):
        for st in arr.status:
            if f": {joint} (" in st.name:
                return st
    return None


@pytest.fixture(scope="module")
def system():
    assert EXE.is_file(), f"{EXE} missing: run tools/setup.sh"
    cals = {c.name: c for c in ax12.calibrations_from_robot(load_robot("hexapod"))}
    emu = EmulatedBus(list(range(1, 9))).start()
    log = open(ROOT / "log" / "test_driver_node.log", "w")
    proc = subprocess.Popen(
        [str(EXE), "--ros-args", "-p", f"port:={emu.device}", "-p", "latency_timer_ms:=4.0",
         "-p", "control_rate:=50.0", "-p", "feedback_rate:=20.0", "-p", "safe_policy:=hold",
         "-p", "shutdown_policy:=torque_off"],
        stdout=log, stderr=subprocess.STDOUT, env=dict(os.environ))
    rclpy.init()
    client = Client()
    try:
        client.wait(lambda: len(client.states) > 0 or proc.poll() is not None, 30, "joint_states")
        assert proc.poll() is None, (ROOT / "log" / "test_driver_node.log").read_text()
        yield emu, proc, client, cals
    finally:
        if proc.poll() is None:
            proc.kill()
        client.executor.shutdown()
        client.node.destroy_node()
        rclpy.try_shutdown()
        emu.stop()
        log.close()


def test_trajectory_arrives_as_goal_positions(system):
    emu, proc, client, cals = system
    names = list(cals)
    q = {n: 0.0 for n in names}
    q.update(body_joint_1=0.3, body_joint_2=-0.2, leg_R1=0.4)
    client.send(names, [(0.3, [q[n] for n in names])])
    want = {cals[n].servo_id: cals[n].to_ticks(q[n]) for n in names}
    client.wait(lambda: all(emu.goal(i) == t for i, t in want.items()), 5, "goal positions")
    # the emulated servos move there and joint_states report it
    def reached():
        s = client.states[-1]
        pos = dict(zip(s.name, s.position, strict=True))
        return abs(pos.get("body_joint_1", 9) - 0.3) < math.radians(1) and abs(pos.get("leg_R1", 9) - 0.4) < 0.02
    client.wait(reached, 5, "joint_states at the goal")


def test_bad_trajectory_is_rejected_and_robot_holds(system):
    emu, proc, client, cals = system
    before = {i: emu.goal(i) for i in range(1, 9)}
    client.send(["body_joint_1"], [(0.2, [math.radians(120)])])  # beyond the joint limit
    client.send(["no_such_joint"], [(0.2, [0.0])])
    time.sleep(1.0)
    assert {i: emu.goal(i) for i in range(1, 9)} == before
    n = len(client.states)
    time.sleep(0.5)
    assert len(client.states) > n and proc.poll() is None  # still running


def test_diagnostics_report_injected_overload_and_recovery(system):
    emu, proc, client, cals = system
    emu.inject(5, error_bits=32)  # leg_L2, alarm shutdown drops its torque limit

    def overloaded():
        st = _diag(client, "leg_L2")
        return st is not None and st.level == DiagnosticStatus.ERROR and "overload" in st.message
    client.wait(overloaded, 5, "overload in diagnostics")
    assert emu.register(5, ax12.TORQUE_LIMIT) == 0
    emu.inject(5, error_bits=0)
    client.wait(lambda: emu.register(5, ax12.TORQUE_LIMIT) == 1023, 5, "torque limit restored")
    client.wait(lambda: _diag(client, "leg_L2").level == DiagnosticStatus.OK, 5, "leg_L2 ok again")


def test_vanished_servo_leads_to_safe_state(system):
    emu, proc, client, cals = system
    emu.inject(6, gone=True)  # leg_R2

    def safe():
        st = _diag(client, "leg_R2")
        return st is not None and st.level == DiagnosticStatus.ERROR and "not answering" in st.message
    client.wait(safe, 8, "leg_R2 missing")
    values = {kv.key: kv.value for kv in _diag(client, "leg_L1").values}
    assert values["safe_state"] == "True"
    before = emu.goal(1)
    names = list(cals)
    client.send(names, [(0.2, [0.5 if n == "body_joint_1" else 0.0 for n in names])])
    time.sleep(1.0)
    assert emu.goal(1) == before  # holding: trajectories are refused in the safe state


def test_shutdown_turns_torque_off(system):
    emu, proc, client, cals = system
    assert emu.register(1, ax12.TORQUE_ENABLE) == 1
    proc.send_signal(signal.SIGINT)
    proc.wait(10)
    assert all(emu.register(i, ax12.TORQUE_ENABLE) == 0 for i in (1, 2, 3, 4, 5, 7, 8))


@pytest.mark.parametrize("policy,torque_after", [("torque_off", 0), ("hold", 1)])
def test_sigterm_applies_the_shutdown_policy(policy, torque_after):
    emu = EmulatedBus(list(range(1, 9))).start()
    proc = subprocess.Popen([str(EXE), "--ros-args", "-p", f"port:={emu.device}", "-p", "latency_timer_ms:=4.0",
                             "-p", f"shutdown_policy:={policy}"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, env=dict(os.environ))
    try:
        deadline = time.monotonic() + 30
        while emu.register(8, ax12.TORQUE_ENABLE) != 1 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert emu.register(8, ax12.TORQUE_ENABLE) == 1  # started up, torque on
        time.sleep(0.5)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(10) is not None
        assert all(emu.register(i, ax12.TORQUE_ENABLE) == torque_after for i in range(1, 9))
    finally:
        if proc.poll() is None:
            proc.kill()
        emu.stop()
