"""executor_node as installed: the execute_gait action against a scripted driver and evaluation (real rclpy).

The scripted driver answers each trajectory on execution_status as the contract says (ACCEPTED, STARTED,
FINISHED; or REJECTED with a reason) and serves ~/stop; the scripted evaluation publishes one
CycleDisplacement per cycle at the GaitPlan's cycle times. The whole chain with the real driver, the
emulated bus and the simulated robot is in test_loop.py.
"""

import threading
import time

import pytest
from rclpy.action import ActionClient
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from contact_planner.bringup import in_spin
from contact_planner.executor_node import gait_plan_qos, stamp_id
from contact_planner_interfaces.action import ExecuteGait
from contact_planner_interfaces.msg import CycleDisplacement, ExecutionStatus, GaitPlan

GOAL = dict(robot="hexapod", direction="lateral", contact_switches=2, cycle_period_s=0.6, switch_duration_s=0.1,
            cycles=3)


class ScriptedDriver:
    """Answers trajectories like driver_node (optionally rejecting them) and serves /driver_node/stop."""

    def __init__(self, node):
        self.node, self.reject, self.stops = node, "", 0
        self.pub = node.create_publisher(ExecutionStatus, "execution_status", 10)
        self.pub_cycle = node.create_publisher(CycleDisplacement, "gait_evaluation", 10)
        self.plans: dict[str, GaitPlan] = {}
        node.create_subscription(GaitPlan, "planned_gait", lambda m: self.plans.__setitem__(m.gait_id, m),
                                 gait_plan_qos())
        node.create_subscription(JointTrajectory, "joint_trajectory", self.on_traj, 10)
        node.create_service(Trigger, "/driver_node/stop", self.on_stop)
        self._stop = threading.Event()

    def status(self, tid, state, message="", start=None):
        m = ExecutionStatus(state=state, trajectory_id=tid, message=message)
        if start is not None:
            m.start_stamp = start
        self.pub.publish(m)

    def on_stop(self, _req, resp):
        self.stops += 1
        self._stop.set()
        resp.success, resp.message = True, "stopped"
        return resp

    def on_traj(self, msg):
        if not msg.points:
            self._stop.set()
            return
        threading.Thread(target=self.run, args=(msg,), daemon=True).start()

    def run(self, msg):
        tid = stamp_id(msg.header.stamp)
        if self.reject:
            self.status(tid, ExecutionStatus.REJECTED, self.reject)
            return
        self._stop.clear()
        self.status(tid, ExecutionStatus.ACCEPTED)
        start = self.node.get_clock().now()
        self.status(tid, ExecutionStatus.STARTED, start=start.to_msg())
        deadline = time.monotonic() + 2.0
        while tid not in self.plans and time.monotonic() < deadline:
            time.sleep(0.01)
        bounds = list(self.plans[tid].cycle_start_s)
        for k in range(len(bounds) - 1):
            if self._stop.wait(bounds[k + 1] - bounds[k]):
                self.status(tid, ExecutionStatus.STOPPED, "stop requested")
                return
            c = CycleDisplacement(gait_id=tid, cycle_index=k, dx_bl=0.01 * k, dy_bl=0.1, valid=True)
            self.pub_cycle.publish(c)
        self.status(tid, ExecutionStatus.FINISHED)


@pytest.fixture(scope="module")
def action(ros, start_node_module):
    driver = ScriptedDriver(ros.node)
    client = ActionClient(ros.node, ExecuteGait, "execute_gait")
    client.spin_executor = ros.executor  # goals are sent from its thread (see bringup.in_spin)
    start_node_module("executor_node", {"grid": 11, "status_timeout_s": 3.0},
                      ready=lambda: client.server_is_ready())
    return client, driver


def run_goal(client, cancel_after_feedback: int | None = None, **fields):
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
        while len(feedback) < cancel_after_feedback and time.monotonic() < deadline:
            time.sleep(0.02)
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
    assert [f.cycle_index for f in feedback] == [1, 2, 3]
    assert all(f.has_measurement for f in feedback)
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
    assert not feedback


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

    from contact_planner.gait import Gait, cycle_sequence
    from contact_planner.robot import load_robot
    from contact_planner.simulate import simulate_gait

    client, driver = action
    driver.reject = ""
    res, feedback = run_goal(client, **TRUE_GOAL)
    r = res.result
    assert r.success, r.message
    assert [f.cycle_index for f in feedback] == [1] and len(r.measured) == 1
    gait = Gait.from_dict(json.loads(r.gait_json))
    assert gait.field_model == "true" and gait.solver.startswith("se2_dp")
    sim = simulate_gait(load_robot("hexapod"), cycle_sequence(gait, None, 1)).per_cycle
    p = r.predicted
    assert (p.dx_bl, p.dy_bl, p.dtheta_rad) == pytest.approx((sim.dx_bl, sim.dy_bl, sim.dtheta_rad), abs=1e-4)
    assert p.dy_bl > 0.1 and abs(p.dtheta_rad) <= 0.05 + 1e-9
    s = r.simulated[0]  # the executed trajectory simulated: its 0.02 s set-points and switch phases (measured
    assert (s.dx_bl, s.dy_bl, s.dtheta_rad) == pytest.approx((p.dx_bl, p.dy_bl, p.dtheta_rad), abs=2e-3)  # 2.3e-4)


def test_bad_true_model_goal_is_refused_with_the_reason(action):
    client, _ = action
    for fields, needle in ((dict(path="circle:200"), "leaves the joint limits"),
                           (dict(path="circle:30", cycle_period_s=0.3), "servo speed at a 0.3 s cycle"),
                           (dict(path="spiral:3"), "expected circle:R")):
        res, feedback = run_goal(client, **{**TRUE_GOAL, **fields})
        assert not res.result.success and "bad goal" in res.result.message and needle in res.result.message
        assert not feedback
    res, _ = run_goal(client, **GOAL)
    assert res.result.success, res.result.message
