"""executor_node: the `execute_gait` action (contact_planner_interfaces/action/ExecuteGait).

A thin ROS adapter over `execution`: a goal is planned (or its `gait_json`
replayed) into the executed cycles; the node publishes the `GaitPlan` on
`planned_gait` (transient local) and the trajectory on `joint_trajectory`,
then follows the driver's `execution_status` for that trajectory id
(ACCEPTED / REJECTED with the reason / STARTED / FINISHED / ABORTED /
STOPPED) and the evaluation's `gait_evaluation` cycles. Feedback goes out at
every completed cycle (measured when a pose source is present, else when the
cycle's time has passed) with the tracking error (max |set-point - joint
state| over the joints, rad). The result holds the prediction, the offline
simulation of the executed cycles and the measured cycles. A cancel calls the
driver's stop service (empty trajectory when it has none) and returns what
was measured so far. One goal at a time; a second goal while one runs is
rejected.

Parameters: robot (hexapod: default for goals without one), grid (0: the
robot's default), trajectory_dt (0.02 s), status_timeout_s (5.0: wait for the
driver to accept), measure_timeout_s (3.0: wait for the last measured cycles
after FINISHED), stop_service (/driver_node/stop), preload (true: load or
build the default robot's atlas at start-up, before serving).
"""

from __future__ import annotations

import threading
import time

import numpy as np
import rclpy
from builtin_interfaces.msg import Duration, Time
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from contact_planner_interfaces.action import ExecuteGait
from contact_planner_interfaces.msg import CycleDisplacement, ExecutionStatus, GaitPlan

from . import execution
from .planner import Planner
from .request import DEFAULT_EXECUTE_CYCLES, DEFAULT_TRAJECTORY_DT, PlanningError, PlanRequest
from .robot import RobotConfigError, load_robot

NAN = float("nan")

STATE_NAMES = {ExecutionStatus.ACCEPTED: "accepted", ExecutionStatus.REJECTED: "rejected",
               ExecutionStatus.STARTED: "started", ExecutionStatus.FINISHED: "finished",
               ExecutionStatus.ABORTED: "aborted", ExecutionStatus.STOPPED: "stopped"}


def stamp_id(stamp: Time) -> str:
    """The trajectory / gait id: "<sec>.<nanosec:09d>" of a header stamp."""
    return f"{stamp.sec}.{stamp.nanosec:09d}"


def time_s(stamp: Time) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def duration_msg(t: float) -> Duration:
    ns = int(round(t * 1e9))
    return Duration(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def trajectory_msg(tr, stamp: Time) -> JointTrajectory:
    """JointTrajectoryArray -> trajectory_msgs/JointTrajectory stamped `stamp` (its id)."""
    msg = JointTrajectory()
    msg.header.stamp = stamp
    msg.joint_names = list(tr.joint_names)
    for t, q in zip(tr.times, tr.positions, strict=True):
        msg.points.append(JointTrajectoryPoint(positions=[float(v) for v in q], time_from_start=duration_msg(t)))
    return msg


def cycle_msg(gait_id: str, index: int, value: dict, predicted: dict | None, stamp: Time | None = None,
              valid: bool = True, reason: str = "") -> CycleDisplacement:
    """A CycleDisplacement from displacement dicts (or Displacement values) dx_bl, dy_bl, dtheta_rad."""
    value = value.to_dict() if hasattr(value, "to_dict") else value
    predicted = predicted.to_dict() if hasattr(predicted, "to_dict") else predicted
    m = CycleDisplacement(gait_id=gait_id, cycle_index=int(index), valid=valid, reason=reason)
    if stamp is not None:
        m.header.stamp = stamp
    m.dx_bl, m.dy_bl, m.dtheta_rad = (float(value[k]) for k in ("dx_bl", "dy_bl", "dtheta_rad"))
    p = predicted or {}
    m.predicted_dx_bl, m.predicted_dy_bl, m.predicted_dtheta_rad = (
        float(p.get(k, NAN)) for k in ("dx_bl", "dy_bl", "dtheta_rad"))
    return m


def gait_plan_msg(ex: execution.Execution, stamp: Time) -> GaitPlan:
    """The GaitPlan of an execution whose trajectory is stamped `stamp`."""
    gid = stamp_id(stamp)
    msg = GaitPlan(gait_id=gid, robot=ex.robot.name, body_length_m=float(ex.robot.body_length),
                   cycle_start_s=[float(t) for t in ex.cycle_start_s], gait_json=ex.gait_json())
    msg.header.stamp = stamp
    msg.predicted = [cycle_msg(gid, k, p, p, stamp, True, "prediction") for k, p in enumerate(ex.predicted)]
    return msg


def gait_plan_qos() -> QoSProfile:
    return QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


class _Run:
    """What the node hears about one trajectory id (guarded by the node's condition)."""

    def __init__(self, gait_id: str):
        self.gait_id = gait_id
        self.status: list[ExecutionStatus] = []
        self.measured: dict[int, CycleDisplacement] = {}

    def last(self, *states: int) -> ExecutionStatus | None:
        for s in reversed(self.status):
            if s.state in states:
                return s
        return None


class ExecutorNode(Node):
    def __init__(self):
        super().__init__("executor_node")
        for k, v in {"robot": "hexapod", "grid": 0, "trajectory_dt": DEFAULT_TRAJECTORY_DT, "status_timeout_s": 5.0,
                     "measure_timeout_s": 3.0, "stop_service": "/driver_node/stop", "preload": True}.items():
            self.declare_parameter(k, v)
        self.planners: dict[str, Planner] = {}
        if self.get_parameter("preload").value:  # the atlas now, not under the first goal (CPU while the bus runs)
            self.planner("").warm_up()
        self._cond = threading.Condition()
        self._runs: dict[str, _Run] = {}
        self._joints: JointState | None = None
        self._busy = False
        io = MutuallyExclusiveCallbackGroup()
        self.pub_plan = self.create_publisher(GaitPlan, "planned_gait", gait_plan_qos())
        self.pub_traj = self.create_publisher(JointTrajectory, "joint_trajectory", 10)
        self.create_subscription(ExecutionStatus, "execution_status", self.on_status, 50, callback_group=io)
        self.create_subscription(CycleDisplacement, "gait_evaluation", self.on_cycle, 50, callback_group=io)
        # best effort: only the latest state matters, and a reliable reader that lags would hold the driver's writer
        self.create_subscription(JointState, "joint_states", self.on_joints, qos_profile_sensor_data, callback_group=io)
        self.stop_client = self.create_client(Trigger, str(self.get_parameter("stop_service").value),
                                              callback_group=ReentrantCallbackGroup())
        self.server = ActionServer(self, ExecuteGait, "execute_gait", self.execute, goal_callback=self.on_goal,
                                   cancel_callback=lambda _g: CancelResponse.ACCEPT,
                                   callback_group=ReentrantCallbackGroup())
        self.get_logger().info("serving the execute_gait action")

    # ------------------------------------------------------------------ topics
    def on_status(self, msg: ExecutionStatus) -> None:
        with self._cond:
            run = self._runs.get(msg.trajectory_id)
            if run is not None:
                run.status.append(msg)
                self._cond.notify_all()

    def on_cycle(self, msg: CycleDisplacement) -> None:
        with self._cond:
            run = self._runs.get(msg.gait_id)
            if run is not None:
                run.measured[int(msg.cycle_index)] = msg
                self._cond.notify_all()

    def on_joints(self, msg: JointState) -> None:
        self._joints = msg

    # ------------------------------------------------------------------ planning
    def planner(self, name: str) -> Planner:
        name = name or str(self.get_parameter("robot").value)
        if name not in self.planners:
            self.planners[name] = Planner(name, grid=int(self.get_parameter("grid").value) or None)
        return self.planners[name]

    def build(self, goal) -> execution.Execution:
        """Plan the goal (or replay its gait_json) into the executed cycles (0 cycles: the paper's 5)."""
        dt = float(self.get_parameter("trajectory_dt").value)
        req = PlanRequest.from_fields(goal, {"cycles": DEFAULT_EXECUTE_CYCLES, "trajectory_dt": dt})
        if goal.gait_json:
            name = req.robot or str(self.get_parameter("robot").value)
            robot = self.planners[name].robot if name in self.planners else load_robot(name)
            res = execution.result_from_json(robot, goal.gait_json)
            return execution.build_execution(robot, res, req.cycles, req.cycle_period_s, req.switch_duration_s, dt)
        return execution.plan_execution(self.planner(req.robot), req)

    # ------------------------------------------------------------------ action
    def on_goal(self, _goal) -> GoalResponse:
        with self._cond:
            if self._busy:
                self.get_logger().warn("execute_gait: a goal is running; new goal rejected")
                return GoalResponse.REJECT
            self._busy = True
        return GoalResponse.ACCEPT

    def execute(self, goal_handle):
        try:
            return self._execute(goal_handle)
        except Exception as exc:  # noqa: BLE001 - a bug must not kill the node; report it as internal
            self.get_logger().error(f"execute_gait: internal error: {exc!r}")
            import traceback

            self.get_logger().error(traceback.format_exc())
            goal_handle.abort()
            return ExecuteGait.Result(success=False, message=f"internal error: {exc!r}")
        finally:
            with self._cond:
                self._busy = False

    def _execute(self, goal_handle):
        goal = goal_handle.request
        result = ExecuteGait.Result()
        try:
            ex = self.build(goal)
        except (PlanningError, RobotConfigError, ValueError) as exc:
            goal_handle.abort()
            result.message = f"bad goal: {exc}"
            self.get_logger().warn(f"execute_gait refused: {exc}")
            return result
        stamp = self.get_clock().now().to_msg()
        gid = stamp_id(stamp)
        g = ex.result.gait
        result.gait_id, result.objective, result.gait_json = gid, float(g.objective), ex.gait_json()
        result.predicted = cycle_msg(gid, 0, g.predicted.to_dict(), g.predicted.to_dict(), stamp, True, "prediction")
        run = _Run(gid)
        with self._cond:
            self._runs = {gid: run}
        if not self._driver_matched(float(self.get_parameter("status_timeout_s").value)):
            goal_handle.abort()
            result.message = ("no driver: nothing subscribes to joint_trajectory or publishes execution_status "
                              "(is driver_node running?)")
            return result
        self.pub_plan.publish(gait_plan_msg(ex, stamp))
        self.pub_traj.publish(trajectory_msg(ex.trajectory, stamp))
        self.get_logger().info(f"execute_gait {gid}: {ex.cycles} cycles of {g.robot} {g.direction}, "
                               f"{ex.duration_s:.1f} s, {len(ex.trajectory.times)} set-points")
        outcome = self._follow(goal_handle, ex, run)
        # the offline simulation after the run: its CPU burst never competes with the bus while the robot moves
        sim = execution.simulate_execution(ex)
        result.simulated = [cycle_msg(gid, k, s, p, stamp, True, "offline simulation")
                            for k, (s, p) in enumerate(zip(sim, ex.predicted, strict=True))]
        with self._cond:
            result.measured = [run.measured[k] for k in sorted(run.measured)]
        n_meas = len(result.measured)
        if outcome == "canceled":
            result.message = f"canceled: robot stopped; {n_meas} of {ex.cycles} cycles measured"
            goal_handle.canceled()
        elif outcome == "finished":
            result.success = True
            result.message = f"{ex.cycles} cycles executed, {n_meas} measured"
            goal_handle.succeed()
        else:
            result.message = outcome
            goal_handle.abort()
        self.get_logger().info(f"execute_gait {gid}: {result.message}")
        return result

    def _driver_matched(self, timeout: float) -> bool:
        """Wait until a driver subscribes to joint_trajectory and publishes execution_status (discovery)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.pub_traj.get_subscription_count() > 0 and self.count_publishers("execution_status") > 0:
                return True
            time.sleep(0.05)
        return False

    def _wait(self, run: _Run, pred, timeout: float, goal_handle=None):
        """Wait for pred() under the condition (or a cancel request); returns pred()'s value or None."""
        end = time.monotonic() + timeout
        with self._cond:
            while True:
                v = pred()
                if v or (goal_handle is not None and goal_handle.is_cancel_requested):
                    return v
                left = end - time.monotonic()
                if left <= 0 or not rclpy.ok():
                    return None
                self._cond.wait(min(left, 0.1))

    def _follow(self, goal_handle, ex: execution.Execution, run: _Run) -> str:
        """Follow the driver through one trajectory: 'finished', 'canceled' or the failure message."""
        S = ExecutionStatus
        timeout = float(self.get_parameter("status_timeout_s").value)
        first = self._wait(run, lambda: run.last(S.ACCEPTED, S.REJECTED), timeout, goal_handle)
        if goal_handle.is_cancel_requested:
            self._stop()
            return "canceled"
        if first is None:
            return (f"the driver did not acknowledge the trajectory on execution_status within {timeout:g} s "
                    f"(is driver_node running?)")
        if first.state == S.REJECTED:
            return f"the driver rejected the gait: {first.message}"
        started = self._wait(run, lambda: run.last(S.STARTED, S.ABORTED, S.STOPPED),
                             first.approach_s + timeout, goal_handle)
        if goal_handle.is_cancel_requested:
            self._stop()
            return "canceled"
        if started is None or started.state != S.STARTED:
            return "the driver did not start the trajectory" + (f": {started.message}" if started else "")
        t0 = time_s(started.start_stamp)
        measuring = self.count_publishers("gait_evaluation") > 0
        sent = 0
        deadline = time.monotonic() + ex.duration_s + timeout
        while True:
            end = self._wait(run, lambda: run.last(S.FINISHED, S.ABORTED, S.STOPPED), 0.1, goal_handle)
            if goal_handle.is_cancel_requested:
                self._stop()
                self._wait(run, lambda: run.last(S.STOPPED, S.ABORTED), timeout)
                return "canceled"
            sent = self._feedback(goal_handle, ex, run, t0, sent, measuring)
            if end is not None:
                break
            if time.monotonic() > deadline:
                return f"the driver did not finish the trajectory within {ex.duration_s + timeout:.1f} s"
        if end.state != S.FINISHED:
            return f"the driver {STATE_NAMES[end.state]} the trajectory: {end.message}"
        if measuring:
            wait = float(self.get_parameter("measure_timeout_s").value)
            self._wait(run, lambda: len(run.measured) >= ex.cycles, wait)
        self._feedback(goal_handle, ex, run, t0, sent, measuring, final=True)
        return "finished"

    def _feedback(self, goal_handle, ex, run: _Run, t0: float, sent: int, measuring: bool, final=False) -> int:
        """Feedback for each cycle completed since the last (measured, or timed without a pose source)."""
        now = self.get_clock().now().nanoseconds * 1e-9
        elapsed = now - t0
        with self._cond:
            measured = dict(run.measured)
        done = len(measured) if measuring else int(np.searchsorted(ex.cycle_start_s[1:], elapsed, side="right"))
        done = min(done, ex.cycles)
        if final:
            done = max(done, len(measured))
        while sent < done:
            fb = ExecuteGait.Feedback(cycle_index=sent + 1, elapsed_s=float(elapsed),
                                      tracking_error_rad=self.tracking_error(ex, elapsed),
                                      state="finished" if final and sent + 1 == done else "running")
            if sent in measured:
                fb.has_measurement, fb.last_cycle = True, measured[sent]
            goal_handle.publish_feedback(fb)
            sent += 1
        return sent

    def tracking_error(self, ex: execution.Execution, elapsed: float) -> float:
        """max |set-point(elapsed) - reported position| over the trajectory's joints (rad); NaN without states."""
        js = self._joints
        if js is None:
            return NAN
        tr = ex.trajectory
        t = min(max(elapsed, 0.0), float(tr.times[-1]))
        have = dict(zip(js.name, js.position, strict=False))
        err = [abs(float(np.interp(t, tr.times, tr.positions[:, j])) - have[n])
               for j, n in enumerate(tr.joint_names) if n in have]
        return float(max(err)) if err else NAN

    def _stop(self) -> None:
        """Stop the robot: the driver's stop service, or an empty trajectory when it has none."""
        if self.stop_client.wait_for_service(timeout_sec=1.0):
            done = threading.Event()
            fut = self.stop_client.call_async(Trigger.Request())
            fut.add_done_callback(lambda _f: done.set())
            if done.wait(3.0) and fut.result() is not None:
                self.get_logger().info(f"driver stop: {fut.result().message}")
                return
        self.get_logger().warn("driver stop service unanswered: publishing an empty trajectory")
        self.pub_traj.publish(JointTrajectory())


def main(args=None) -> None:
    rclpy.init(args=args)
    node = None
    ex = MultiThreadedExecutor(num_threads=4)
    try:
        node = ExecutorNode()
        ex.add_node(node)
        ex.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        ex.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
