"""driver_node as installed, the real rclpy and dynamixel-sdk, the pty emulator (isolated ROS domain)."""

import math
import signal
import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from contact_planner_interfaces.msg import ExecutionStatus
from hexapod_driver import ax12
from hexapod_driver.config import load_driver_config
from hexapod_driver.emulator import EMULATED_MISSING_TIMEOUT_MS, EmulatorProcess
from hexapod_driver.trajectory_msg import to_msg

CFG = load_driver_config("hexapod")
CAL = CFG.by_name
NAMES = CFG.names


class Driver:
    """A running driver_node on an emulator, with everything it publishes collected."""

    def __init__(self, ros, start_node, emu, params, ns=""):
        self.ros, self.emu = ros, emu
        self.states, self.diags, self.status = [], [], []
        n = ros.node
        self.subs = [n.create_subscription(JointState, f"{ns}/joint_states", self.states.append, 50),
                     n.create_subscription(DiagnosticArray, f"{ns}/diagnostics", self.diags.append, 10),
                     n.create_subscription(ExecutionStatus, f"{ns}/execution_status", self.status.append, 50)]
        self.pub = n.create_publisher(JointTrajectory, f"{ns}/joint_trajectory", 10)
        self.stop_client = n.create_client(Trigger, f"{ns}/driver_node/stop")
        self.param_client = n.create_client(SetParameters, f"{ns}/driver_node/set_parameters")
        # the emulator shares 2 busy cores: a reply can take 50 ms, so wait 20 ms and call a servo missing
        # after 160 ms without a reply; control_rate is an integer on purpose
        base = {"port": emu.device, "latency_timer_ms": 4.0, "reply_wait_ms": 20.0, "missing_timeout_ms": 160.0,
                "control_rate": 50, "feedback_rate": 20.0}
        self.proc = start_node("driver_node", {**base, **params}, client=ros, ready=lambda: len(self.states) > 0,
                               log_name="driver_node" + ns.replace("/", "_"),
                               extra_args=["-r", f"__ns:={ns}"] if ns else ())
        ros.wait_until(lambda: n.count_subscribers(f"{ns}/joint_trajectory") > 0, 10, "the driver's subscription")

    def close(self):
        for s in self.subs:
            self.ros.node.destroy_subscription(s)
        self.ros.node.destroy_publisher(self.pub)

    def send(self, points, names=NAMES, stamp=(0, 0)):
        times = [t for t, _ in points]
        self.pub.publish(to_msg(names, times, [q for _, q in points], stamp=stamp))

    def events(self, tid):
        return [m for m in self.status if m.trajectory_id == tid]

    def wait_state(self, tid, state, timeout=10):
        return self.ros.wait_until(lambda: [m for m in self.events(tid) if m.state == state], timeout,
                                   f"state {state} of {tid}")[-1]

    def diag(self, what):
        for arr in reversed(self.diags):
            for st in arr.status:
                if st.name.endswith(what) or f": {what} (" in st.name:
                    return st
        return None

    def set_param(self, name, value, kind):
        field = {ParameterType.PARAMETER_DOUBLE: "double_value", ParameterType.PARAMETER_INTEGER: "integer_value",
                 ParameterType.PARAMETER_STRING: "string_value"}[kind]
        v = ParameterValue(type=kind, **{field: value})
        resp = self.ros.call(self.param_client, SetParameters.Request(parameters=[Parameter(name=name, value=v)]))
        return resp.results[0]

    def pose(self):
        s = self.states[-1]
        return dict(zip(s.name, s.position, strict=True))


def pose(**q):
    return [q.get(n, 0.0) for n in NAMES]


@pytest.fixture(scope="module")
def driver(ros, start_node_module):
    emu = EmulatorProcess(list(range(1, 9))).start()
    d = Driver(ros, start_node_module, emu, {"max_trajectory_points": 2000, "approach_speed": 2.0})
    try:
        yield d
    finally:
        d.proc.stop()
        d.close()
        emu.stop()


def test_trajectory_runs_with_approach_and_status(driver):
    q = pose(body_joint_1=0.3, body_joint_2=-0.2, leg_R1=0.4)
    driver.send([(0.2, q), (0.4, q)], stamp=(7, 5))
    tid = "7.000000005"
    acc = driver.wait_state(tid, ExecutionStatus.ACCEPTED)
    # staged: the feet are down (stance 0); the body joints 0.3 rad at 2 rad/s, then leg_R1 0.4 rad
    assert acc.approach_s == pytest.approx(0.3 / 2.0 + 0.4 / 2.0, rel=1e-6) and acc.points == 2
    assert "body joints 0.15 s, leg joints 0.20 s" in acc.message
    started = driver.wait_state(tid, ExecutionStatus.STARTED)
    t_acc = acc.header.stamp.sec + acc.header.stamp.nanosec * 1e-9
    t0 = started.start_stamp.sec + started.start_stamp.nanosec * 1e-9
    assert t0 - t_acc == pytest.approx(acc.approach_s, abs=0.03)  # time 0 comes after the approach
    driver.wait_state(tid, ExecutionStatus.FINISHED)
    want = {CAL[n].servo_id: CAL[n].to_ticks(v) for n, v in zip(NAMES, q, strict=True)}
    driver.ros.wait_until(lambda: all(driver.emu.goal(i) == t for i, t in want.items()), 5, "goal positions")

    def reached():
        p = driver.pose()
        return abs(p["body_joint_1"] - 0.3) < math.radians(1) and abs(p["leg_R1"] - 0.4) < 0.02
    driver.ros.wait_until(reached, 5, "joint_states at the goal")


def test_bad_trajectories_are_rejected_with_the_reason_and_the_robot_holds(driver):
    before = {i: driver.emu.goal(i) for i in range(1, 9)}
    driver.send([(0.2, [math.radians(120)])], names=["body_joint_1"], stamp=(8, 1))
    driver.send([(0.2, [0.0])], names=["no_such_joint"], stamp=(8, 2))
    driver.send([(0.01 * (k + 1), pose()) for k in range(2001)], stamp=(8, 3))  # over the cap of 2000
    assert "outside" in driver.wait_state("8.000000001", ExecutionStatus.REJECTED).message
    assert "unknown joints" in driver.wait_state("8.000000002", ExecutionStatus.REJECTED).message
    over = driver.ros.wait_until(lambda: [m for m in driver.status if "cap of 2000" in m.message], 5, "cap")
    assert over[-1].state == ExecutionStatus.REJECTED and over[-1].points == 2001
    time.sleep(0.3)
    assert {i: driver.emu.goal(i) for i in range(1, 9)} == before and driver.proc.alive()


def test_replacement_then_empty_trajectory_stops_and_holds(driver):
    slow = [(0.5 + 0.5 * k, pose(body_joint_1=0.5 * math.sin(k))) for k in range(20)]
    driver.send(slow, stamp=(9, 1))
    driver.wait_state("9.000000001", ExecutionStatus.STARTED)
    driver.send(slow, stamp=(9, 2))
    aborted = driver.wait_state("9.000000001", ExecutionStatus.ABORTED)
    assert "replaced by 9.000000002" in aborted.message
    driver.wait_state("9.000000002", ExecutionStatus.STARTED)
    driver.pub.publish(JointTrajectory())  # empty: stop
    driver.wait_state("9.000000002", ExecutionStatus.STOPPED, timeout=5)
    g = driver.emu.goal(1)
    time.sleep(0.5)
    assert driver.emu.goal(1) == g  # holding where the ramp ended
    assert not driver.events("9.000000002")[-1].state == ExecutionStatus.FINISHED


def test_a_trajectory_received_again_while_it_runs_is_not_restarted_and_its_answer_is_repeated(driver):
    """A sender that did not hear ACCEPTED resends the same message (same stamp): the motion goes on, the
    ACCEPTED comes again; once the trajectory ended, the same message runs anew."""
    short = [(0.3 + 0.3 * k, pose(body_joint_1=0.2 * math.sin(k))) for k in range(6)]
    tid = "17.000000001"
    driver.send(short, stamp=(17, 1))
    driver.wait_state(tid, ExecutionStatus.STARTED)
    driver.send(short, stamp=(17, 1))
    driver.ros.wait_until(lambda: len([m for m in driver.events(tid) if m.state == ExecutionStatus.ACCEPTED]) == 2,
                          5, "the repeated ACCEPTED")
    driver.wait_state(tid, ExecutionStatus.FINISHED)
    states = [m.state for m in driver.events(tid)]
    assert ExecutionStatus.ABORTED not in states and states.count(ExecutionStatus.STARTED) == 1, states
    acc = [m for m in driver.events(tid) if m.state == ExecutionStatus.ACCEPTED]
    def s(t):
        return t.sec + t.nanosec * 1e-9
    # the same event (its monotonic times converted to ROS time again: microseconds apart)
    assert s(acc[1].header.stamp) == pytest.approx(s(acc[0].header.stamp), abs=1e-3)
    assert s(acc[1].start_stamp) == pytest.approx(s(acc[0].start_stamp), abs=1e-3)
    n = len(driver.events(tid))
    driver.send(short, stamp=(17, 1))  # ended: the same message is a new run
    driver.ros.wait_until(lambda: [m for m in driver.events(tid)[n:] if m.state == ExecutionStatus.STARTED], 10,
                          "the second run's STARTED")
    driver.ros.wait_until(lambda: [m for m in driver.events(tid)[n:] if m.state == ExecutionStatus.FINISHED], 10,
                          "the second run's FINISHED")


def test_stop_service_ramps_down(driver):
    slow = [(0.5 + 0.5 * k, pose(body_joint_2=0.4 * math.sin(k))) for k in range(20)]
    driver.send(slow, stamp=(10, 1))
    driver.wait_state("10.000000001", ExecutionStatus.STARTED)
    resp = driver.ros.call(driver.stop_client, Trigger.Request())
    assert resp.success and "stopping" in resp.message
    driver.wait_state("10.000000001", ExecutionStatus.STOPPED, timeout=5)


def test_hostile_trajectories_get_a_short_reason_and_the_node_serves_on(driver):
    """A 100 kB joint name is quoted shortly; a malformed message is REJECTED with the reason (no
    traceback); a start 2^31-1 s ahead is refused with the maximum lead time."""
    from rclpy.serialization import serialize_message

    long_name = "x" * 100_000
    driver.send([(0.2, [0.0])], names=[long_name], stamp=(13, 1))
    m = driver.wait_state("13.000000001", ExecutionStatus.REJECTED)
    assert "unknown joints" in m.message and "(100000 characters)" in m.message and len(m.message) < 400
    good = serialize_message(to_msg(["body_joint_1"], [0.2], [[0.0]], stamp=(13, 2)))
    broken = bytearray(good)
    broken[28:32] = (0x7FFFFFF0).to_bytes(4, "little")  # the first name's length: far past the end
    driver.pub.publish(bytes(broken))
    driver.pub.publish(bytes(good[:30]))  # truncated in the names
    bad = driver.ros.wait_until(lambda: [x for x in driver.status if x.state == ExecutionStatus.REJECTED
                                         and "malformed message" in x.message], 5, "malformed messages refused")
    assert all(len(x.message) < 300 for x in bad)
    driver.send([(0.2, [0.0])], names=["body_joint_1"], stamp=(2**31 - 1, 0))
    far = driver.wait_state(f"{2**31 - 1}.000000000", ExecutionStatus.REJECTED)
    assert "exceeds the maximum lead of 30 s (parameter max_lead_s" in far.message
    assert "Traceback" not in driver.proc.log(200_000) and driver.proc.alive()
    assert "x" * 100 not in driver.proc.log(400_000)  # nor whole in the log
    driver.send([(0.2, [0.05])], names=["body_joint_1"], stamp=(13, 3))  # and it still moves
    driver.wait_state("13.000000003", ExecutionStatus.FINISHED)


def test_safety_parameters_are_read_only_and_motion_ones_wait_for_idle(driver):
    for name, value, kind in [("shutdown_policy", "hold", ParameterType.PARAMETER_STRING),
                              ("safe_policy", "torque_off", ParameterType.PARAMETER_STRING),
                              ("max_trajectory_points", 10_000_000, ParameterType.PARAMETER_INTEGER),
                              ("missing_timeout_ms", 5000.0, ParameterType.PARAMETER_DOUBLE),
                              ("watchdog_s", 60.0, ParameterType.PARAMETER_DOUBLE),
                              ("stall_s", 60.0, ParameterType.PARAMETER_DOUBLE),
                              ("max_lead_s", 3600.0, ParameterType.PARAMETER_DOUBLE)]:
        r = driver.set_param(name, value, kind)
        assert not r.successful and "read-only" in r.reason.lower(), name
    slow = [(0.5 + 0.5 * k, pose(body_joint_1=0.3 * math.sin(k))) for k in range(12)]
    driver.send(slow, stamp=(14, 1))
    driver.wait_state("14.000000001", ExecutionStatus.STARTED)
    for name, value, kind in [("approach_speed", 6.0, ParameterType.PARAMETER_DOUBLE),
                              ("control_rate", 5.0, ParameterType.PARAMETER_DOUBLE),
                              ("approach_mode", "direct", ParameterType.PARAMETER_STRING)]:
        r = driver.set_param(name, value, kind)
        assert not r.successful and "while a trajectory runs" in r.reason, name
    assert driver.set_param("comm_window_s", 10.0, ParameterType.PARAMETER_DOUBLE).successful  # diagnostics only
    driver.ros.call(driver.stop_client, Trigger.Request())
    driver.wait_state("14.000000001", ExecutionStatus.STOPPED, timeout=5)
    driver.ros.wait_until(lambda: driver.set_param("approach_speed", 2.0, ParameterType.PARAMETER_DOUBLE).successful,
                          5, "approach_speed settable once idle")


def test_a_too_short_reply_is_a_counted_error_and_the_bus_thread_lives(driver):
    """A valid but too-short status reply (the issue's IndexError): counted, missing, safe state, ERROR on
    diagnostics (not STALE), joint_states go on; recovered once the servo answers properly."""
    emu = driver.emu
    emu.inject(4, short_reply=True)  # leg_R1
    driver.ros.wait_until(lambda: (d := driver.diag("leg_R1")) and d.level == DiagnosticStatus.ERROR
                          and "not answering" in d.message, 8, "leg_R1 missing")
    bus = driver.diag("bus")
    assert bus.level == DiagnosticStatus.ERROR and "stopped answering" in bus.message
    n = len(driver.states)
    time.sleep(0.5)
    assert len(driver.states) > n and driver.proc.alive()
    emu.inject(4, short_reply=False)
    driver.ros.wait_until(lambda: driver.diag("bus").level == DiagnosticStatus.OK, 8, "recovered")
    assert "IndexError" not in driver.proc.log(200_000)


def test_a_stopped_driver_aborts_on_resume_without_a_jump(ros_function, start_node):
    """SIGSTOP for 2 s mid-trajectory, then SIGCONT: the trajectory is aborted with the stall, the goals
    stay where they were, diagnostics WARN about the stall."""
    with EmulatorProcess(list(range(1, 9))) as emu:
        d = Driver(ros_function, start_node, emu, {"approach_speed": 2.0}, ns="/stall")
        _stall_then_resume(d)
        d.proc.stop()
        d.close()


def _stall_then_resume(driver) -> None:
    slow = [(0.5 + 0.25 * k, pose(body_joint_1=0.4 * math.sin(k / 2))) for k in range(30)]
    driver.send(slow, stamp=(15, 1))
    driver.wait_state("15.000000001", ExecutionStatus.STARTED)
    time.sleep(0.5)
    driver.proc.send_signal(signal.SIGSTOP)
    t_stop = time.monotonic()
    try:
        # the goals once the last write sent before the stop has reached the servos (a fresh-clone run, the
        # realtime tier on two workers: a write still in the pseudo-terminal moved one servo 3 ticks after a
        # snapshot taken at once)
        before = {i: driver.emu.goal(i) for i in range(1, 9)}
        while time.monotonic() < t_stop + 1.0:
            time.sleep(0.1)
            now = {i: driver.emu.goal(i) for i in range(1, 9)}
            if now == before:
                break
            before = now
        time.sleep(max(0.0, t_stop + 2.0 - time.monotonic()))
    finally:
        driver.proc.send_signal(signal.SIGCONT)
    ab = driver.wait_state("15.000000001", ExecutionStatus.ABORTED)
    assert "control stalled for" in ab.message
    time.sleep(0.3)
    after = {i: driver.emu.goal(i) for i in range(1, 9)}
    assert max(abs(after[i] - before[i]) for i in before) <= 2  # ticks: no jump along the trajectory
    driver.ros.wait_until(lambda: (b := driver.diag("bus")) and b.level == DiagnosticStatus.WARN
                          and "control stalled" in b.message, 5, "stall on diagnostics")


def test_parameters_are_checked_and_live(driver):
    ok = driver.set_param("feedback_rate", 40, ParameterType.PARAMETER_INTEGER)  # an integer for a float
    assert ok.successful, ok.reason
    t0, n0 = time.monotonic(), len(driver.states)
    time.sleep(1.0)
    rate = (len(driver.states) - n0) / (time.monotonic() - t0)
    assert rate > 30  # joint_states follow the new feedback rate (was 20 Hz)
    bad = driver.set_param("control_rate", -5.0, ParameterType.PARAMETER_DOUBLE)
    assert not bad.successful and "control_rate" in bad.reason
    bad = driver.set_param("approach_mode", "bogus", ParameterType.PARAMETER_STRING)
    assert not bad.successful and "one of" in bad.reason
    ro = driver.set_param("port", "/dev/null", ParameterType.PARAMETER_STRING)
    assert not ro.successful and "read-only" in ro.reason.lower()
    assert driver.set_param("feedback_rate", 20.0, ParameterType.PARAMETER_DOUBLE).successful


def test_error_bits_warning_or_safe_state_and_recovery(driver):
    emu = driver.emu
    emu.inject(3, error_bits=1)  # input voltage: a warning, motion continues
    driver.ros.wait_until(lambda: (d := driver.diag("leg_L1")) and d.level == DiagnosticStatus.WARN
                          and "input_voltage" in d.message, 5, "input voltage warning")
    assert driver.diag("bus").level == DiagnosticStatus.OK
    emu.inject(3, error_bits=0)
    emu.inject(5, error_bits=32)  # overload: alarm shutdown drops the torque limit; safe state
    driver.ros.wait_until(lambda: (d := driver.diag("leg_L2")) and d.level == DiagnosticStatus.ERROR
                          and "overload" in d.message, 5, "overload in diagnostics")
    assert driver.diag("bus").level == DiagnosticStatus.ERROR
    driver.send([(0.2, pose())], stamp=(11, 1))
    assert "safe state" in driver.wait_state("11.000000001", ExecutionStatus.REJECTED).message
    emu.inject(5, error_bits=0)
    driver.ros.wait_until(lambda: emu.register(5, ax12.TORQUE_LIMIT) == 1023, 5, "torque limit restored")
    driver.ros.wait_until(lambda: driver.diag("bus").level == DiagnosticStatus.OK, 5, "recovered")


def test_vanished_servo_leads_to_safe_state_and_back(driver):
    emu = driver.emu
    emu.inject(6, gone=True)  # leg_R2
    driver.ros.wait_until(lambda: (d := driver.diag("leg_R2")) and "not answering" in d.message, 8, "leg_R2 missing")
    assert driver.diag("bus").level == DiagnosticStatus.ERROR
    emu.inject(6, gone=False)
    driver.ros.wait_until(lambda: driver.diag("bus").level == DiagnosticStatus.OK, 8, "recovered")
    driver.ros.wait_until(lambda: driver.diag("leg_R2").level == DiagnosticStatus.WARN, 5, "errors in the window")


def _started_driver(ros, start_node, emu, **params):
    return Driver(ros, start_node, emu, params, ns="/signals")


@pytest.mark.parametrize("policy,torque_after", [("torque_off", 0), ("hold", 1)])
def test_sigterm_applies_the_shutdown_policy(ros_function, start_node, policy, torque_after):
    with EmulatorProcess(list(range(1, 9))) as emu:
        d = _started_driver(ros_function, start_node, emu, shutdown_policy=policy)
        assert all(emu.register(i, ax12.TORQUE_ENABLE) == 1 for i in range(1, 9))
        d.send([(0.5 + 0.5 * k, pose(body_joint_1=0.2 * math.sin(k))) for k in range(20)], stamp=(16, 1))
        d.wait_state("16.000000001", ExecutionStatus.STARTED)
        d.proc.send_signal(signal.SIGTERM)
        assert d.proc.proc.wait(10) == 0
        ab = d.wait_state("16.000000001", ExecutionStatus.ABORTED)  # the running trajectory is answered
        assert ab.message == f"driver shutting down (shutdown policy {policy})"
        assert all(emu.register(i, ax12.TORQUE_ENABLE) == torque_after for i in range(1, 9))
        said = "applied to 8 servos" if policy == "torque_off" else "the servos keep their last goals"
        assert f"shutdown policy {policy} {'' if policy == 'torque_off' else 'applied: '}{said}" in d.proc.log()


def test_two_sigints_50_ms_apart_still_turn_torque_off(ros_function, start_node):
    with EmulatorProcess(list(range(1, 9))) as emu:
        d = _started_driver(ros_function, start_node, emu, shutdown_policy="torque_off")
        assert all(emu.register(i, ax12.TORQUE_ENABLE) == 1 for i in range(1, 9))
        d.proc.send_signal(signal.SIGINT)
        time.sleep(0.05)
        d.proc.send_signal(signal.SIGINT)
        t0 = time.monotonic()
        assert d.proc.proc.wait(10) == 0
        assert time.monotonic() - t0 < 5.0  # bounded
        assert all(emu.register(i, ax12.TORQUE_ENABLE) == 0 for i in range(1, 9))


def test_port_gone_is_reported_refused_and_recovered(ros_function, start_node, tmp_path):
    link = str(tmp_path / "ttyUSB_emulated")
    with EmulatorProcess(list(range(1, 9)), link=link) as emu:
        d = Driver(ros_function, start_node, emu, {"port": link}, ns="/unplug")
        emu.unplug()
        d.ros.wait_until(lambda: (b := d.diag("bus")) and b.level == DiagnosticStatus.ERROR
                         and "port" in b.message, 5, "port error on diagnostics")
        assert d.diag("leg_L1").level == DiagnosticStatus.ERROR and d.proc.alive()
        d.send([(0.2, pose())], stamp=(12, 1))
        assert "port unavailable" in d.wait_state("12.000000001", ExecutionStatus.REJECTED).message
        emu.replug()
        d.ros.wait_until(lambda: d.diag("bus").level == DiagnosticStatus.OK, 8, "recovered after replug")
        d.send([(0.2, pose(body_joint_1=0.1))], stamp=(12, 2))
        d.wait_state("12.000000002", ExecutionStatus.FINISHED)
        d.proc.stop()
        d.close()


def test_a_failing_bus_loop_is_the_safe_state_reported_and_restarted():
    import rclpy
    from rclpy.parameter import Parameter

    from hexapod_driver.driver_node import DriverNode

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = DriverNode(context=ctx, parameter_overrides=[Parameter("mock", value=True)])
        assert node.diagnostics().status[0].level == DiagnosticStatus.OK

        step = node.loop.step
        calls = []

        def boom():
            calls.append(1)
            if len(calls) == 1:
                raise RuntimeError("injected failure")
            return step()
        node.loop.step = boom
        deadline = time.monotonic() + 5
        while node.loop.crashes == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        st = node.diagnostics().status[0]
        assert st.level == DiagnosticStatus.ERROR and "bus thread error (RuntimeError: injected failure)" in st.message
        while len(calls) < 20 and time.monotonic() < deadline:  # restarted: the loop runs again
            time.sleep(0.01)
        assert node.bus_thread_alive and len(calls) >= 20
        vals = {kv.key: kv.value for kv in node.diagnostics().status[0].values}
        assert vals["bus_thread_restarts"] == "1" and "injected failure" in vals["last_bus_thread_error"]
        node.destroy_node()  # the policy is applied at shutdown
        assert all(t[ax12.TORQUE_ENABLE[0]] == 0 for t in node.bus.tables.values())
    finally:
        ctx.try_shutdown()


def test_bad_start_up_values_end_with_one_clear_line():
    import subprocess

    from ros_support import NODE_DIR

    for params, needle in ((["-p", "control_rate:=-5.0", "-p", "mock:=true"], "control_rate"),
                           (["-p", "robot:=centipede", "-p", "mock:=true"], "no 'joints'")):
        out = subprocess.run([str(NODE_DIR / "driver_node"), "--ros-args", *params], capture_output=True,
                             text=True, timeout=60)
        assert out.returncode == 1 and needle in out.stderr and "Traceback" not in out.stderr, out.stderr


def test_the_readme_service_example_moves_the_emulated_servos(ros_function, start_node):
    """planner_node's /plan_gait with publish (the README's example, shorter) executed by driver_node."""
    from contact_planner_interfaces.srv import PlanGait

    with EmulatorProcess(list(range(1, 9))) as emu:
        d = Driver(ros_function, start_node, emu, {"approach_speed": 2.0,
                                                    "missing_timeout_ms": EMULATED_MISSING_TIMEOUT_MS},
                   ns="/readme")  # a loaded machine may starve the emulator: not the finding here
        start_node("planner_node", {"grid": 11, "robots": "hexapod"}, client=ros_function, service="/readme/plan_gait",
                   extra_args=["-r", "__ns:=/readme"], log_name="planner_node_readme")
        client = ros_function.node.create_client(PlanGait, "/readme/plan_gait")
        before = {i: emu.goal(i) for i in range(1, 9)}
        req = PlanGait.Request(robot="hexapod", direction="lateral", contact_switches=6, pair=True, publish=True,
                               cycle_period_s=1.0)

        def planned():  # the atlas loads in the background; a planner started a moment ago may not have
            # discovered the driver's subscription yet (a loaded machine): it says so, and the call is made again
            r = ros_function.call(client, req, timeout=120.0)
            if "the trajectory went nowhere" in r.message:
                return None
            return r if r.success or "building" not in r.message else None
        resp = ros_function.wait_until(planned, 120, "the plan", poll=0.5)
        assert resp.success, resp.message
        started = d.wait_state(resp.gait_id, ExecutionStatus.STARTED, timeout=20)
        assert started.approach_s > 0 and started.points > 10
        d.ros.wait_until(lambda: {i: emu.goal(i) for i in range(1, 9)} != before, 5, "the servos' goals to move")
        d.wait_state(resp.gait_id, ExecutionStatus.FINISHED, timeout=30)
        assert not [m for m in d.events(resp.gait_id) if m.state in (ExecutionStatus.REJECTED,
                                                                     ExecutionStatus.ABORTED)]
        d.proc.stop()
        d.close()
