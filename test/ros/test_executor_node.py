"""executor_node as installed: the execute_gait action against a scripted driver and evaluation (real rclpy).

The scripted driver answers each trajectory on execution_status as the contract says (ACCEPTED, STARTED,
FINISHED; or REJECTED with a reason), publishes joint_states and serves ~/stop; the scripted evaluation
publishes one CycleDisplacement per cycle at the GaitPlan's cycle times. Faults are injected into both:
a driver that goes silent mid-gait, an evaluation that stops or reports invalid cycles. The whole chain
with the real driver, the emulated bus and the simulated robot is in test_loop.py.
"""

import signal
import threading
import time

import pytest
from rclpy.action import ActionClient
from rclpy.qos import qos_profile_sensor_data
from ros_support import ROOT, RosClient
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from contact_planner.ros.closed_loop import in_spin
from contact_planner.ros.messages import gait_plan_qos, stamp_id
from contact_planner_interfaces.action import ExecuteGait
from contact_planner_interfaces.msg import CycleDisplacement, ExecutionStatus, GaitPlan

APPROACH_S = 0.6  # the scripted driver's approach before STARTED
GOAL = dict(robot="hexapod", direction="lateral", contact_switches=2, cycle_period_s=0.6, switch_duration_s=0.1,
            cycles=3)


class ScriptedDriver:
    """Answers trajectories like driver_node (optionally rejecting them) and serves /driver_node/stop."""

    def __init__(self, node):
        self.node, self.reject, self.stops = node, "", 0
        self.fault = ""  # "silent": everything stops 0.5 s into the run; "no_capture": no cycles from cycle 1;
        # "invalid": every cycle invalid (NaN); "restarted": joint states (silent before) resume 0.3 s after the
        # trajectory arrives, as a driver started just before the goal
        self.trajectories: list[str] = []  # ids of the non-empty trajectories received
        self.unheard: list[str] = []  # "deaf": the first trajectory, dropped; "late": every trajectory (and no
        # joint states) until `late_s` after the first, as a driver started again that the executor discovers late
        self.late_s = 0.0
        self.repeats = 0  # trajectories received again (answered with ACCEPTED, not run)
        self.silent = threading.Event()
        self.pub = node.create_publisher(ExecutionStatus, "execution_status", 10)
        self.pub_joints = node.create_publisher(JointState, "joint_states", qos_profile_sensor_data)
        node.create_timer(0.05, self.on_joint_timer)
        self.pub_cycle = node.create_publisher(CycleDisplacement, "gait_evaluation", 10)
        self.plans: dict[str, GaitPlan] = {}
        node.create_subscription(GaitPlan, "planned_gait", lambda m: self.plans.__setitem__(m.gait_id, m),
                                 gait_plan_qos())
        node.create_subscription(JointTrajectory, "joint_trajectory", self.on_traj, 10)
        node.create_service(Trigger, "/driver_node/stop", self.on_stop)
        self._stop = threading.Event()

    def status(self, tid, state, message="", start=None, approach_s=0.0):
        m = ExecutionStatus(state=state, trajectory_id=tid, message=message, approach_s=approach_s)
        if start is not None:
            m.start_stamp = start
        self.pub.publish(m)

    def on_joint_timer(self):
        if not self.silent.is_set():
            self.pub_joints.publish(JointState(name=["body_joint_1"], position=[0.0]))

    def on_stop(self, _req, resp):
        self.stops += 1
        self._stop.set()
        resp.success, resp.message = True, "stopped"
        return resp

    def on_traj(self, msg):
        if not msg.points:
            self._stop.set()
            return
        tid = stamp_id(msg.header.stamp)
        if self.fault == "deaf" and not self.unheard:  # a subscription matched after the first message
            self.unheard.append(tid)
            return
        if self.fault == "late":
            if not self.unheard:
                self.late_until = time.monotonic() + self.late_s
            if time.monotonic() < self.late_until:
                self.unheard.append(tid)
                return
            self.silent.clear()
        if tid in self.trajectories:  # sent again: as driver_node, the ACCEPTED again, not a second run
            self.repeats += 1
            self.status(tid, ExecutionStatus.ACCEPTED, approach_s=APPROACH_S)
            return
        self.trajectories.append(tid)
        threading.Thread(target=self.run, args=(msg,), daemon=True).start()

    def run(self, msg):
        tid = stamp_id(msg.header.stamp)
        if self.fault == "restarted":
            threading.Timer(0.3, self.silent.clear).start()
        if self.reject:
            self.status(tid, ExecutionStatus.REJECTED, self.reject)
            return
        self._stop.clear()
        self.status(tid, ExecutionStatus.ACCEPTED, approach_s=APPROACH_S)
        if self._stop.wait(APPROACH_S):
            self.status(tid, ExecutionStatus.STOPPED, "stop requested")
            return
        start = self.node.get_clock().now()
        t_start = time.monotonic()  # the cycles end at their times from STARTED, however late the plan comes
        self.status(tid, ExecutionStatus.STARTED, start=start.to_msg())
        deadline = time.monotonic() + 2.0
        while tid not in self.plans and time.monotonic() < deadline:
            time.sleep(0.01)
        bounds = list(self.plans[tid].cycle_start_s)
        if self.fault == "silent":  # a driver killed 0.5 s into the run: no status, no joint states
            time.sleep(0.5)
            self.silent_since = time.monotonic()
            self.silent.set()
            return
        for k in range(len(bounds) - 1):  # (relative waits after the plan's lookup drifted past measure_timeout_s)
            if self._stop.wait(max(0.0, t_start + bounds[k + 1] - time.monotonic())):
                self.status(tid, ExecutionStatus.STOPPED, "stop requested")
                return
            c = CycleDisplacement(gait_id=tid, cycle_index=k, dx_bl=0.01 * k, dy_bl=0.1, valid=True)
            if self.fault == "frozen":  # a capture that sees a robot that never moves
                c.dx_bl = c.dy_bl = 0.0
            if self.fault == "invalid":
                c.dx_bl, c.dy_bl, c.valid, c.reason = float("nan"), float("nan"), False, "no motion-capture poses"
            if not (self.fault == "no_capture" and k >= 1):
                self.pub_cycle.publish(c)
        self.status(tid, ExecutionStatus.FINISHED)


DRIVER_SILENCE_S = 2.0  # executor_node's driver_silence_s here (default 1 s): the scripted driver's joint states
# come from this test process's timer; a fresh-clone run saw a 1 s gap in them fail a goal mid-run
MEASURE_TIMEOUT_S = 2.0  # the scripted cycles come from the test process, whose threads a loaded machine delays
# (a fresh-clone run: a cycle's measurement came more than 1 s after its end and the feedback went without it)


@pytest.fixture(scope="module")
def action(ros, start_node_module):
    driver = ScriptedDriver(ros.node)
    client = ActionClient(ros.node, ExecuteGait, "execute_gait")
    client.spin_executor = ros.executor  # goals are sent from its thread (see closed_loop.in_spin)
    proc = start_node_module("executor_node", {"grid": 11, "status_timeout_s": 3.0,
                                               "measure_timeout_s": MEASURE_TIMEOUT_S, "repair_evaluations": 4,
                                               "driver_silence_s": DRIVER_SILENCE_S},
                             ready=lambda: client.server_is_ready())
    driver.proc = proc
    return client, driver


def cycles_of(feedback):
    """The per-cycle feedback (not the planning / approach / progress / capture notes)."""
    return [f for f in feedback if f.state in ("running", "finished")]


def run_goal(client, cancel_after_feedback: int | None = None, cancel_after_s: float | None = None, **fields):
    feedback = []
    fut = in_spin(client.spin_executor, client.send_goal_async, ExecuteGait.Goal(**fields),
                  feedback_callback=lambda f: feedback.append(f.feedback))
    done = threading.Event()
    fut.add_done_callback(lambda _f: done.set())
    assert done.wait(60.0)
    handle = fut.result()
    assert handle.accepted
    if cancel_after_feedback is not None:  # cancel once that many cycles were reported
        deadline = time.monotonic() + 30.0
        while len(cycles_of(feedback)) < cancel_after_feedback and time.monotonic() < deadline:
            time.sleep(0.02)
        in_spin(client.spin_executor, handle.cancel_goal_async)
    if cancel_after_s is not None:
        time.sleep(cancel_after_s)
        run_goal.cancelled_at = time.monotonic()
        in_spin(client.spin_executor, handle.cancel_goal_async)
    rfut = in_spin(client.spin_executor, handle.get_result_async)
    done2 = threading.Event()
    rfut.add_done_callback(lambda _f: done2.set())
    assert done2.wait(60.0)
    return rfut.result(), feedback


def test_action_succeeds_with_feedback_per_cycle_and_all_three_displacements(action):
    client, driver = action
    driver.reject = ""
    res, feedback = run_goal(client, **GOAL)
    r = res.result
    assert r.success, r.message
    assert "3 valid, 0 invalid" in r.message
    assert [f.cycle_index for f in cycles_of(feedback)] == [1, 2, 3]
    assert all(f.has_measurement for f in cycles_of(feedback))
    assert {"planning", "moving"} <= {f.state for f in feedback}  # progress while planning and within cycles
    assert [m.cycle_index for m in r.measured] == [0, 1, 2] and r.measured[2].dx_bl == pytest.approx(0.02)
    assert len(r.simulated) == 3 and all(s.dy_bl > 0.05 for s in r.simulated)  # lateral: travels left
    assert r.predicted.dy_bl > 0.05 and r.simulated[0].predicted_dy_bl == pytest.approx(r.predicted.dy_bl)
    assert r.gait_id in driver.plans and len(driver.plans[r.gait_id].cycle_start_s) == 4


def test_rejected_gait_fails_with_the_drivers_reason(action):
    client, driver = action
    driver.reject = "leg_L1 at 75.0 deg is beyond its limit 60.0 deg"
    try:
        res, feedback = run_goal(client, **GOAL)
    finally:
        driver.reject = ""
    assert not res.result.success and "beyond its limit 60.0 deg" in res.result.message
    assert not cycles_of(feedback)


def test_cancel_calls_the_drivers_stop_and_returns_partial_results(action):
    client, driver = action
    stops = driver.stops
    res, feedback = run_goal(client, cancel_after_feedback=1, **{**GOAL, "cycles": 5})
    r = res.result
    assert not r.success and r.message.startswith("canceled"), r.message
    assert driver.stops == stops + 1
    assert 0 < len(r.measured) < 5 and len(r.simulated) == 5


def test_bad_goal_is_refused_and_the_node_keeps_serving(action):
    client, _ = action
    res, _ = run_goal(client, **{**GOAL, "contact_switches": 1})
    assert not res.result.success and "bad goal" in res.result.message
    res, _ = run_goal(client, **{**GOAL, "gait_json": "{not json"})
    assert not res.result.success and "JSON" in res.result.message


TRUE_GOAL = dict(robot="hexapod", direction="lateral", contact_switches=2, field_model="true", samples=24,
                 max_rotation=0.05, switch_duration_s=0.1, cycles=1)  # the default 4 s cycle: within servo speed


def test_true_model_goal_executes_and_its_prediction_is_the_offline_simulation(action):
    import json

    from contact_planner.core.gait import Gait, cycle_sequence
    from contact_planner.core.robot import load_robot
    from contact_planner.model.simulate import simulate_gait

    client, driver = action
    driver.reject = ""
    res, feedback = run_goal(client, **TRUE_GOAL)
    r = res.result
    assert r.success, r.message
    assert [f.cycle_index for f in cycles_of(feedback)] == [1] and len(r.measured) == 1
    gait = Gait.from_dict(json.loads(r.gait_json))
    assert gait.field_model == "true" and gait.solver.startswith("se2_dp")
    sim = simulate_gait(load_robot("hexapod"), cycle_sequence(gait, None, 1)).per_cycle
    p = r.predicted
    assert (p.dx_bl, p.dy_bl, p.dtheta_rad) == pytest.approx((sim.dx_bl, sim.dy_bl, sim.dtheta_rad), abs=1e-4)
    assert p.dy_bl > 0.1 and abs(p.dtheta_rad) <= 0.05 + 1e-9
    s = r.simulated[0]  # the executed trajectory simulated: its 0.02 s set-points and switch phases (measured
    assert (s.dx_bl, s.dy_bl, s.dtheta_rad) == pytest.approx((p.dx_bl, p.dy_bl, p.dtheta_rad), abs=2e-3)  # 2.3e-4)


def test_a_goal_with_verify_executes_the_plan_as_mujoco_confirmed_or_repaired_it(action):
    """verify: the plan is played in the MuJoCo world (and repaired there) before it runs; the executed gait
    carries MuJoCo's cycle as `expected`, the message says what MuJoCo found, the prediction is the executed
    gait's own."""
    import json

    from contact_planner.core.gait import Gait
    from contact_planner.core.robot import load_robot
    from contact_planner.execution.executed_plan import result_from_json

    client, driver = action
    driver.reject = ""
    res, _ = run_goal(client, **TRUE_GOAL, verify=True)
    r = res.result
    assert r.success, r.message
    assert "planned and played in MuJoCo:" in r.message and "rad per cycle, prediction" in r.message, r.message
    d = json.loads(r.gait_json)
    assert set(d["verified"]) >= {"per_cycle", "meets_bounds", "problems"}
    assert d["expected"] == d["verified"]["per_cycle"]
    assert ("repaired (" in r.message) == ("mujoco_repair" in d["notes"]), r.message
    g = Gait.from_dict(d)
    replay = result_from_json(load_robot("hexapod"), r.gait_json)  # a verified gait replays (the loop's offline run)
    assert replay.gait.switch_indices == g.switch_indices and replay.verified is None
    assert (r.predicted.dx_bl, r.predicted.dy_bl) == pytest.approx((g.predicted.dx_bl, g.predicted.dy_bl), abs=1e-9)
    res, _ = run_goal(client, **TRUE_GOAL)  # without verify: nothing played, nothing said
    assert res.result.success and "MuJoCo" not in res.result.message
    assert "verified" not in json.loads(res.result.gait_json)


def test_bad_true_model_goal_is_refused_with_the_reason(action):
    client, _ = action
    for fields, needle in ((dict(path="circle:200"), "leaves the joint limits"),
                           (dict(path="circle:30", cycle_period_s=0.3), "servo speed at a 0.3 s cycle"),
                           (dict(path="spiral:3"), "expected circle:R")):
        res, feedback = run_goal(client, **{**TRUE_GOAL, **fields})
        assert not res.result.success and "bad goal" in res.result.message and needle in res.result.message
        assert not cycles_of(feedback)
    res, _ = run_goal(client, **GOAL)
    assert res.result.success, res.result.message


def test_progress_feedback_during_the_approach(action):
    client, _ = action
    res, feedback = run_goal(client, **{**GOAL, "cycles": 1})
    assert res.result.success, res.result.message
    approach = [f for f in feedback if f.state == "approaching"]
    assert approach and all(-APPROACH_S - 0.5 < f.elapsed_s < 0.5 for f in approach), [f.elapsed_s for f in approach]


def test_a_driver_that_goes_silent_mid_gait_aborts_the_goal_within_its_silence_bound(action):
    client, driver = action
    driver.fault = "silent"
    try:
        res, feedback = run_goal(client, **{**GOAL, "cycles": 5})
        took = time.monotonic() - driver.silent_since
    finally:
        driver.fault = ""
        driver.silent.clear()
    r = res.result
    assert not r.success and "the driver stopped reporting" in r.message, r.message
    assert took < DRIVER_SILENCE_S + 1.5, f"answered {took:.1f} s after the driver went silent"


def test_a_driver_restarted_just_before_a_goal_is_not_taken_for_a_silent_one(action):
    """Joint states last heard longer ago than driver_silence_s (a driver killed and started again): the silence
    counts from the send."""
    client, driver = action
    driver.silent.set()
    time.sleep(DRIVER_SILENCE_S + 0.5)
    driver.fault = "restarted"
    try:
        res, _ = run_goal(client, **GOAL)
    finally:
        driver.fault = ""
        driver.silent.clear()
    assert res.result.success, res.result.message


def test_a_trajectory_the_driver_did_not_hear_is_sent_again_and_runs_once(action):
    """A driver whose subscription matched after the executor sent (or a killed driver's endpoints still in
    the graph): the executor resends the same trajectory until the driver answers; it runs once."""
    client, driver = action
    driver.fault, driver.unheard, driver.repeats = "deaf", [], 0
    try:
        res, feedback = run_goal(client, **GOAL)
    finally:
        driver.fault = ""
    r = res.result
    assert r.success, r.message
    assert driver.unheard == [r.gait_id] and driver.trajectories.count(r.gait_id) == 1
    assert len(cycles_of(feedback)) == GOAL["cycles"]


def test_a_driver_discovered_after_the_silence_bound_still_gets_status_timeout_to_answer(action):
    """A driver started again since the last goal, which the executor's discovery finds only after the send (a
    killed driver's endpoints still in the graph): neither status nor joint states for longer than
    driver_silence_s after the send, then it answers a resend; the goal runs (silence counts from its answer)."""
    client, driver = action
    driver.silent.set()
    driver.fault, driver.unheard, driver.late_s = "late", [], DRIVER_SILENCE_S + 0.3
    try:
        res, feedback = run_goal(client, **GOAL)
    finally:
        driver.fault = ""
        driver.silent.clear()
    r = res.result
    assert r.success, r.message
    assert len(driver.unheard) >= 3 and set(driver.unheard) == {r.gait_id}, driver.unheard
    assert driver.trajectories.count(r.gait_id) == 1 and len(cycles_of(feedback)) == GOAL["cycles"]


def test_invalid_measured_cycles_are_no_success_and_the_message_counts_them(action):
    client, driver = action
    driver.fault = "invalid"
    try:
        res, feedback = run_goal(client, **GOAL)
    finally:
        driver.fault = ""
    r = res.result
    assert not r.success and "0 valid, 3 invalid, 0 not reported" in r.message, r.message
    assert any(f.state.startswith("capture stopped") for f in feedback)


def test_a_capture_that_stops_fails_the_goal_and_the_feedback_says_when(action):
    client, driver = action
    driver.fault = "no_capture"
    try:
        res, feedback = run_goal(client, **GOAL)
    finally:
        driver.fault = ""
    r = res.result
    assert not r.success and "1 valid, 0 invalid, 2 not reported" in r.message, r.message
    stopped = [f for f in feedback if f.state.startswith("capture stopped")]
    assert len(stopped) == 1 and "cycle 1 was not reported" in stopped[0].state, [f.state for f in feedback]
    assert [f.has_measurement for f in cycles_of(feedback)] == [True, False, False]


OPTIMISE_GOAL = dict(robot="hexapod", direction="lateral", contact_switches=4, field_model="true", path="optimise",
                     budget_s=15.0, samples=24, cycles=1)


def test_cancel_while_planning_stops_the_planning_and_sends_nothing(action):
    client, driver = action
    before = list(driver.trajectories)
    res, feedback = run_goal(client, cancel_after_s=2.0, **OPTIMISE_GOAL)
    took = time.monotonic() - run_goal.cancelled_at
    r = res.result
    assert not r.success and "canceled while planning: nothing was sent" in r.message, r.message
    assert took < 2.5, f"the canceled plan answered {took:.1f} s after the cancel"
    time.sleep(0.5)
    assert driver.trajectories == before
    assert any(f.state == "planning" for f in feedback)


def test_a_second_goal_while_one_runs_is_rejected_and_the_reason_logged(action):
    client, driver = action
    feedback = []
    fut = in_spin(client.spin_executor, client.send_goal_async, ExecuteGait.Goal(**{**GOAL, "cycles": 5}),
                  feedback_callback=lambda f: feedback.append(f.feedback))
    done = threading.Event()
    fut.add_done_callback(lambda _f: done.set())
    assert done.wait(60.0) and fut.result().accepted
    first = fut.result()
    try:
        fut2 = in_spin(client.spin_executor, client.send_goal_async, ExecuteGait.Goal(**GOAL))
        done2 = threading.Event()
        fut2.add_done_callback(lambda _f: done2.set())
        assert done2.wait(30.0)
        assert not fut2.result().accepted
    finally:
        in_spin(client.spin_executor, first.cancel_goal_async)
        rfut = in_spin(client.spin_executor, first.get_result_async)
        done3 = threading.Event()
        rfut.add_done_callback(lambda _f: done3.set())
        assert done3.wait(30.0)
    RosClient.wait_until(lambda: "goal rejected: another goal is running" in driver.proc.log(100_000), 5.0,
                         "the rejection's reason in the executor's log")


def test_goals_name_only_served_robots_and_messages_disclose_no_paths(action):
    client, _ = action
    for name in ("/etc/passwd", "/proc/self/environ", "walker", "../config/hexapod.yaml"):
        res, _ = run_goal(client, **{**GOAL, "robot": name})
        m = res.result.message
        assert not res.result.success and "is not served by executor_node" in m, m
        assert str(ROOT) not in m and "install" not in m and "root:" not in m, m


def test_bad_gait_json_at_the_action_is_a_field_error_and_a_replay_is_not_echoed(action):
    import json

    client, _ = action
    res, _ = run_goal(client, **GOAL)
    good = res.result.gait_json
    g = json.loads(good)
    tried = [("[" * 10**7, "gait_json"), (json.dumps({**g, "pair": "x"}), "gait_json.pair"),
             (json.dumps({**g, "cycles": [1]}), "gait_json.cycles"), (json.dumps({**g, "cycles": "abc"}),
                                                                       "gait_json.cycles"),
             (json.dumps({**g, "samples": "MARK"}).replace('"MARK"', "Infinity"), "gait_json"),
             (json.dumps({**g, "patterns": [["x"] * 6] * 6}), "gait_json.patterns"),
             (json.dumps({**g, "predicted": {**g["predicted"], "dx_bl": "MARK"}}).replace('"MARK"', "NaN"),
              "gait_json"),
             (good[:-1] + ', "pad": "' + "x" * 10**7 + '"}', "gait_json")]
    for text, field in tried:
        assert text != good
        res, _ = run_goal(client, **{**GOAL, "gait_json": text})
        m = res.result.message
        assert not res.result.success and m.startswith("bad goal: ") and field in m and len(m) < 300, m[:300]
        assert "internal error" not in m
    res, _ = run_goal(client, **{**GOAL, "gait_json": good})
    assert res.result.success, res.result.message
    assert res.result.gait_json == ""  # the client has it: not echoed back


def _signal_goal(ros, start_node, fields, sig, double=False, when="running"):
    """A second executor (its own action name) given a goal, signalled while it runs or plans."""
    client = ActionClient(ros.node, ExecuteGait, "sig/execute_gait")
    client.spin_executor = ros.executor
    topics = ("joint_trajectory", "execution_status", "joint_states", "gait_evaluation", "planned_gait")
    remaps = [a for t in topics for a in ("-r", f"{t}:=/{t}")]  # in /sig: only the action (and the node) moved
    proc = start_node("executor_node", {"grid": 11, "status_timeout_s": 3.0, "measure_timeout_s": MEASURE_TIMEOUT_S,
                                        "stop_service": "/driver_node/stop"},
                      extra_args=["-r", "__ns:=/sig", *remaps],
                      log_name=f"executor_signal_{when}", ready=lambda: client.server_is_ready(), timeout=60)
    feedback = []
    fut = in_spin(client.spin_executor, client.send_goal_async, ExecuteGait.Goal(**fields),
                  feedback_callback=lambda f: feedback.append(f.feedback))
    done = threading.Event()
    fut.add_done_callback(lambda _f: done.set())
    assert done.wait(60.0) and fut.result().accepted
    rfut = in_spin(client.spin_executor, fut.result().get_result_async)
    want = {"running": lambda: cycles_of(feedback), "planning": lambda: any(f.state == "planning" for f in feedback)}
    RosClient.wait_until(want[when], 30.0, f"the goal {when}")
    sent = time.monotonic()
    proc.send_signal(sig)
    if double:
        time.sleep(0.05)
        proc.send_signal(sig)
    got = threading.Event()
    rfut.add_done_callback(lambda _f: got.set())
    answered = got.wait(EXIT_BOUND_S)
    proc.proc.wait(EXIT_BOUND_S + 5)
    ended = time.monotonic() - sent
    return proc, rfut.result().result if answered else None, ended


EXIT_BOUND_S = 5.0 + 1.5  # node_main's shutdown bound, with slack for a loaded machine


@pytest.mark.parametrize("sig,double", [(signal.SIGINT, False), (signal.SIGINT, True), (signal.SIGTERM, False)])
def test_a_signal_during_a_goal_stops_the_robot_answers_the_goal_and_exits(action, ros, start_node, sig, double):
    _, driver = action
    stops = driver.stops
    proc, r, ended = _signal_goal(ros, start_node, {**GOAL, "cycles": 5}, sig, double)
    assert r is not None, f"no result reached the client:\n{proc.log()}"
    assert not r.success and "executor_node shutting down" in r.message, r.message
    assert driver.stops == stops + 1
    assert proc.proc.returncode == 0 and ended < EXIT_BOUND_S, (proc.proc.returncode, ended, proc.log())
    assert "stopped by signal" in proc.log()


def test_a_signal_while_planning_stops_the_planning_answers_and_sends_nothing(action, ros, start_node):
    _, driver = action
    before = list(driver.trajectories)
    proc, r, ended = _signal_goal(ros, start_node, OPTIMISE_GOAL, signal.SIGTERM, when="planning")
    assert r is not None and "shutting down" in r.message and "nothing was sent" in r.message, proc.log()
    assert proc.proc.returncode == 0 and ended < EXIT_BOUND_S, (proc.proc.returncode, ended, proc.log())
    time.sleep(0.5)
    assert driver.trajectories == before


def test_the_loops_result_check_fails_a_run_whose_capture_never_moves(action, ros):
    """`contact-planner loop` (and --hardware: the same check) on a run measured valid but motionless."""
    from argparse import Namespace

    from contact_planner.ros.closed_loop import RunSpec, execute

    client, driver = action
    args = Namespace(robot="hexapod", period=GOAL["cycle_period_s"], switch_duration=GOAL["switch_duration_s"])
    spec = RunSpec("lateral", "lateral", False, GOAL["contact_switches"], GOAL["cycles"])
    lines = []
    driver.fault = "frozen"
    try:
        out = execute(ros.node, client, spec, args, lines.append, threading.Event(), ros.executor)
    finally:
        driver.fault = ""
    assert out.result is not None and out.result.success, out.result.message  # measured, valid, zero
    assert "0.0% of the simulated" in out.error and "did not see the robot move" in out.error, out.error
    assert sum("cycle " in line for line in lines) == GOAL["cycles"]  # one line per cycle, no progress lines
    out = execute(ros.node, client, spec, args, lines.append, threading.Event(), ros.executor)
    assert out.error == "", out.error  # the scripted capture that moves passes
