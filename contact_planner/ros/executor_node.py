"""executor_node: the `execute_gait` action (contact_planner_interfaces/action/ExecuteGait).

A thin ROS adapter over `execution`: a goal is planned (or its `gait_json`
replayed) into the executed cycles; the node publishes the `GaitPlan` on
`planned_gait` (transient local) and the trajectory on `joint_trajectory`,
then follows the driver's `execution_status` for that trajectory id
(ACCEPTED / REJECTED with the reason / STARTED / FINISHED / ABORTED /
STOPPED) and the evaluation's `gait_evaluation` cycles.

Serves only the robots of the `robots` parameter (loaded at start-up; a goal names one, never a
file); messages name fields and robots, never files. A replayed `gait_json` is checked like a robot
file (executed_plan.result_from_json) and not echoed back in the result.

Feedback (`state`): "planning" (elapsed_s: planning time so far, every FEEDBACK_S), "approaching"
(elapsed_s counts up to 0 at the trajectory's start), "moving" (within a cycle, every FEEDBACK_S:
cycle_index cycles done, elapsed_s since the start, tracking error = max |set-point - joint state|
over the joints, rad), "running" / "finished" once per completed cycle (with its measurement when
one came: last_cycle, has_measurement), "capture stopped: <why>" once when the measurement stops
(evaluation gone, a cycle without motion-capture poses or not reported in time).

Results never claim what was not measured: success only when the driver finished the trajectory
and every executed cycle was measured valid (or, with `require_measurement` false, when nothing
publishes gait_evaluation at all: "executed, not measured"); the message counts valid, invalid and
missing cycles. A driver whose execution_status and joint_states both go silent for
`driver_silence_s` after it accepted the goal's trajectory aborts the goal with that reason (an empty
trajectory is published so that a stalled driver stops when it resumes); before its first answer the
trajectory is resent and `status_timeout_s` bounds the wait (a driver started again, not yet discovered).

Cancel: during planning the planning stops (Planner.plan's cancel) and nothing is sent to the
driver; afterwards the driver's stop service is called (an empty trajectory when it has none) and
what was measured so far is returned. Shutdown (SIGINT / SIGTERM, node_main.run_node): a running goal
is cancelled the same way, the robot stopped and the goal answered (aborted, "executor_node shutting
down") before the node exits, within node_main's bound. One goal at a time: a goal while one runs is
rejected and the reason logged (no preemption: cancel the running goal first).
Run records (`record_dir` non-empty; `contact-planner loop` sets it to log/runs): from the moment the
trajectory is sent until its measured cycles are in, the node collects the driver's joint_states,
execution_status and the capture's poses (`pose_topic`), and writes them with the goal's fields, the
plan, the executed trajectory and the evaluation's cycles as a rosbag2 (run_record) in a new folder
`<record_dir>/<stamp>-<robot>-<direction>[-pair]/` before answering the goal (not at shutdown);
a record that cannot be written is logged and never fails the goal.
Parameters: see PARAMS (descriptors with ranges; read-only ones cannot change on a running node).
"""

from __future__ import annotations

import json
import math
import sys
import threading
import time
import traceback
from collections.abc import Callable

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from contact_planner.core.displacement import KEYS
from contact_planner.core.robot import MAX_GRID, RobotConfigError
from contact_planner.execution import executed_plan
from contact_planner.execution import run_record as rr
from contact_planner.planning.planner import Planner
from contact_planner.planning.planner_pool import load_robot_set
from contact_planner.planning.request import (
    DEFAULT_EXECUTE_CYCLES,
    DEFAULT_REPAIR_EVALUATIONS,
    DEFAULT_TRAJECTORY_DT,
    MAX_DT,
    MAX_REPAIR_EVALUATIONS,
    MIN_DT,
    PlanningCancelled,
    PlanningError,
    PlanRequest,
)
from contact_planner.ros.messages import cycle_msg, gait_plan_msg, gait_plan_qos, stamp_id, time_s, trajectory_msg
from contact_planner_interfaces.action import ExecuteGait
from contact_planner_interfaces.msg import CycleDisplacement, ExecutionStatus, GaitPlan
from hexapod_driver import node_params
from hexapod_driver.node_main import run_node
from hexapod_driver.node_params import BOOL, FLOAT, INT, STRING, STRINGS, Param
from hexapod_driver.robot_file import quote

NAN = float("nan")
FEEDBACK_S = 0.5  # progress feedback (planning, approaching, moving) at most this often (s)
FLUSH_S = 0.3  # after a goal ended at shutdown: spin this long more so that its result reaches the client (s)
SHUTDOWN_STOP_WAIT_S = 0.7  # at shutdown: wait this long for the driver's stop service and its answer (s)
RESEND_S = 0.5  # no ACCEPTED or REJECTED heard this long after the trajectory was sent: send it again (s)

PARAMS = {
    "robots": Param(["hexapod", "centipede"], STRINGS,
                    "robots served: package robot names, robot YAML paths or directories of YAMLs; a goal "
                    "may name only these", live=False),
    "robot": Param("hexapod", STRING, "the robot of goals that name none (one of robots)"),
    "grid": Param(0, INT, "atlas grid points per axis (0: each robot's default, else at least 5)", 0, MAX_GRID,
                  live=False),
    "trajectory_dt": Param(DEFAULT_TRAJECTORY_DT, FLOAT, "trajectory set-point spacing (s)", MIN_DT, MAX_DT),
    "status_timeout_s": Param(5.0, FLOAT, "wait this long for the driver's ACCEPTED, STARTED (after the "
                              "approach) and FINISHED (after the trajectory's end) (s)", 0.1, 120.0),
    "measure_timeout_s": Param(3.0, FLOAT, "wait this long after a cycle's end (and after FINISHED) for its "
                               "measured cycle (s)", 0.1, 60.0),
    "driver_silence_s": Param(1.0, FLOAT, "abort a running goal when the driver's execution_status and "
                              "joint_states are both silent this long after it accepted the trajectory (s)", 0.2, 30.0),
    "require_measurement": Param(True, BOOL, "success needs every executed cycle measured valid; false: a run "
                                 "with nothing publishing gait_evaluation succeeds as executed, not measured"),
    "stop_service": Param("driver_node/stop", STRING, "std_srvs/Trigger of the driver called on cancel and "
                          "shutdown (relative: in the node's namespace)", live=False),
    "preload": Param(True, BOOL, "load or build the default robot's atlas at start-up, before serving",
                     live=False),
    "repair_evaluations": Param(DEFAULT_REPAIR_EVALUATIONS, INT, "goals with verify: MuJoCo candidates a repair "
                                "may play to straighten a plan that turns in MuJoCo (physics.repair; about 0.7 s "
                                "each on the hexapod; 0: only the stable re-plan of a plan that tips)", 0,
                                MAX_REPAIR_EVALUATIONS),
    "record_dir": Param("", STRING, "non-empty: every executed goal writes a run record (rosbag2 MCAP + "
                        "summary.json, run_record) in a new folder <record_dir>/<stamp>-<robot>-<direction>",
                        live=False),
    "pose_topic": Param("/vrpn_mocap/hexapod/pose", STRING, "with record_dir: the capture's "
                        "geometry_msgs/PoseStamped recorded beside the joint states", live=False),
    "record_evaluation": Param("", STRING, "with record_dir: the evaluation's settings as JSON (evaluation_node "
                               "parameters: up_axis, max_gap_s, min_servo_motion_rad, ...), kept in the record so "
                               "that `contact-planner evaluate` re-evaluates it the same way", live=False),
}

STATE_NAMES = {ExecutionStatus.ACCEPTED: "accepted", ExecutionStatus.REJECTED: "rejected",
               ExecutionStatus.STARTED: "started", ExecutionStatus.FINISHED: "finished",
               ExecutionStatus.ABORTED: "aborted", ExecutionStatus.STOPPED: "stopped"}


class _Heard:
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


class _Goal:
    """The control of the running goal: its cancel event (a client's cancel or the node's shutdown)."""

    def __init__(self) -> None:
        self.cancel = threading.Event()
        self.shutdown = False  # the cancel comes from the node's shutdown
        self.sent = False  # the trajectory went to the driver
        self.capture = ""  # why the measurement stopped ('' while it runs)
        self.trajectory: JointTrajectory | None = None  # the message sent (resent while no answer is heard)
        self.resent = 0  # how many times
        self.measuring = False  # an evaluation publishes gait_evaluation (seen at the start or during the run)


class _Recording:
    """The messages of one goal's run, collected for its run record (guarded by the node's condition)."""

    def __init__(self) -> None:
        self.joints: list[tuple[float, list[str], list[float]]] = []  # stamp s, names, positions rad
        self.poses: list[tuple[float, tuple, tuple]] = []  # stamp s, position m, quaternion x y z w


def run_record_of(rec: _Recording, ex: executed_plan.Execution, goal, gid: str, stamp: Time, run: _Heard,
                  evaluation: dict):
    """The messages collected for one goal as a run_record.RunRecord (numpy arrays)."""
    g = ex.result.gait
    label = f"{ex.robot.name}-{g.direction}" + ("-pair" if getattr(goal, "pair", False) else "")
    names = rec.joints[0][1] if rec.joints else []
    joints = [(t, q) for t, n, q in rec.joints if n == names and len(q) == len(names)]
    try:
        robot_yaml = open(ex.robot.source, encoding="utf-8").read() if ex.robot.source else ""
    except OSError:
        robot_yaml = ""
    req = {f: getattr(goal, f) for f in goal.get_fields_and_field_types() if f != "gait_json"}
    tr = ex.trajectory
    return rr.RunRecord(
        robot=ex.robot.name, gait_id=gid, label=label, body_length_m=float(ex.robot.body_length),
        cycle_start_s=np.asarray(ex.cycle_start_s, float),
        predicted=np.array([[p[k] for k in KEYS] for p in ex.predicted], float).reshape(-1, 3),
        gait_json=ex.gait_json(), request=req, evaluation=evaluation, robot_yaml=robot_yaml,
        traj_names=list(tr.joint_names), traj_t=np.asarray(tr.times, float), traj_q=np.asarray(tr.positions, float),
        traj_stamp_s=time_s(stamp), joint_names=list(names),
        joint_t=np.array([t for t, _ in joints], float), joint_q=np.array([q for _, q in joints], float).reshape(
            len(joints), len(names)),
        pose_t=np.array([t for t, _, _ in rec.poses], float),
        pose_p=np.array([p for _, p, _ in rec.poses], float).reshape(-1, 3),
        pose_q=np.array([q for _, _, q in rec.poses], float).reshape(-1, 4),
        status=[{"t": time_s(m.header.stamp), "state": int(m.state), "start_s": time_s(m.start_stamp),
                 "approach_s": m.approach_s, "duration_s": m.duration_s, "points": int(m.points),
                 "tracking_error_rad": m.tracking_error_rad, "message": m.message} for m in run.status],
        cycles=[{"index": int(m.cycle_index), "start": time_s(m.start_stamp), "end": time_s(m.end_stamp),
                 "dx_bl": m.dx_bl, "dy_bl": m.dy_bl, "dtheta_rad": m.dtheta_rad, "valid": bool(m.valid),
                 "reason": m.reason, "max_tilt_rad": m.max_tilt_rad, "tipped": bool(m.tipped)}
                for _k, m in sorted(run.measured.items())],
        source="execute_gait")


class _Outcome:
    """How following the driver ended: kind finished / canceled / failed, and what to say."""

    def __init__(self, kind: str, message: str = ""):
        self.kind, self.message = kind, message


class ExecutorNode(Node):
    def __init__(self):
        super().__init__("executor_node")
        self.p = node_params.declare(self, PARAMS)
        log = self.get_logger()
        self.robots = load_robot_set(self.p["robots"], log=log.error)
        if self.p["robot"] not in self.robots:
            log.warn(f"parameter robot {quote(self.p['robot'])} is not served: goals must name a robot")
        self.planners: dict[str, Planner] = {}
        if self.p["preload"] and self.p["robot"] in self.robots:  # the atlas now, not under the first goal
            self.planner(self.p["robot"]).warm_up()
        self.add_on_set_parameters_callback(self.on_set_parameters)
        self.add_post_set_parameters_callback(self.after_set_parameters)
        self._cond = threading.Condition()
        self._runs: dict[str, _Heard] = {}
        self._joints: JointState | None = None
        self._heard_joints = False  # the driver's joint_states were heard once: its silence means something
        self._last_heard = -math.inf  # time.monotonic() of the driver's last status or joint state
        self._busy = False
        self._goal: _Goal | None = None
        self._stopping = False
        self._idle_since = -math.inf
        self._rec: _Recording | None = None  # the running goal's messages for its run record
        self.record_evaluation: dict = {}
        if self.p["record_evaluation"]:
            try:
                self.record_evaluation = dict(json.loads(self.p["record_evaluation"]))
            except (ValueError, TypeError) as exc:
                log.error(f"record_evaluation is not a JSON object ({exc}): records get the default evaluation")
        io = MutuallyExclusiveCallbackGroup()
        self.pub_plan = self.create_publisher(GaitPlan, "planned_gait", gait_plan_qos())
        self.pub_traj = self.create_publisher(JointTrajectory, "joint_trajectory", 10)
        self.sub_status = self.create_subscription(ExecutionStatus, "execution_status", self.on_status, 50,
                                                   callback_group=io)
        self.sub_cycles = self.create_subscription(CycleDisplacement, "gait_evaluation", self.on_cycle, 50,
                                                   callback_group=io)
        # best effort: only the latest state matters, and a reliable reader that lags would hold the driver's writer
        self.create_subscription(JointState, "joint_states", self.on_joints, qos_profile_sensor_data, callback_group=io)
        if self.p["record_dir"]:  # the capture, for the run records only (best effort: vrpn_mocap's QoS)
            self.create_subscription(PoseStamped, self.p["pose_topic"], self.on_pose,
                                     QoSProfile(depth=240, reliability=ReliabilityPolicy.BEST_EFFORT),
                                     callback_group=io)
        self.stop_client = self.create_client(Trigger, self.p["stop_service"], callback_group=ReentrantCallbackGroup())
        self.server = ActionServer(self, ExecuteGait, "execute_gait", self.execute, goal_callback=self.on_goal,
                                   cancel_callback=self.on_cancel, callback_group=ReentrantCallbackGroup())
        log.info(f"serving the execute_gait action for {', '.join(self.robots) or 'no robots'}")

    # ------------------------------------------------------------------ parameters
    def on_set_parameters(self, params) -> SetParametersResult:
        for prm in params:
            spec = PARAMS.get(prm.name)
            if spec is None:
                continue
            if not spec.live:
                return SetParametersResult(successful=False, reason=f"{prm.name} is read-only on a running node")
            v, why = node_params.check(prm.name, spec, prm.value)
            if why:
                return SetParametersResult(successful=False, reason=why)
            if prm.name == "robot" and v not in self.robots:
                return SetParametersResult(successful=False, reason=f"robot {quote(v)} is not served (robots: "
                                                                    f"{', '.join(self.robots)})")
        return SetParametersResult(successful=True)

    def after_set_parameters(self, params) -> None:
        for prm in params:
            if prm.name in PARAMS:
                self.p[prm.name] = node_params.check(prm.name, PARAMS[prm.name], prm.value)[0]

    # ------------------------------------------------------------------ topics
    def on_status(self, msg: ExecutionStatus) -> None:
        with self._cond:
            self._last_heard = time.monotonic()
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
        with self._cond:
            self._joints = msg
            self._heard_joints = True
            self._last_heard = time.monotonic()
            if self._rec is not None:
                t = time_s(msg.header.stamp) or self.now_s()
                self._rec.joints.append((t, list(msg.name), [float(v) for v in msg.position]))

    def on_pose(self, msg: PoseStamped) -> None:
        with self._cond:
            if self._rec is not None:
                p, o = msg.pose.position, msg.pose.orientation
                self._rec.poses.append((time_s(msg.header.stamp), (p.x, p.y, p.z), (o.x, o.y, o.z, o.w)))

    def _silence(self) -> str:
        """Why the driver counts as gone ('' while it reports): status and joint states silent (call locked)."""
        quiet = time.monotonic() - self._last_heard
        if not self._heard_joints or quiet < self.p["driver_silence_s"]:
            return ""
        gone = self.count_publishers(self.sub_status.topic_name) == 0
        return (f"the driver stopped reporting: no execution_status or joint_states for {quiet:.1f} s"
                + (" and nothing publishes them (driver_node shut down or killed)" if gone else
                   " (driver_node killed or stalled: still in the graph)")
                + "; the servos hold their last goal, torqued (Protocol 1.0 servos keep it without a driver)")

    # ------------------------------------------------------------------ planning
    def robot(self, name: str):
        if name not in self.robots:
            raise PlanningError(f"robot: {quote(name)} is not served by executor_node (robots: "
                                f"{', '.join(self.robots) or 'none'})")
        return self.robots[name]

    def planner(self, name: str) -> Planner:
        if name not in self.planners:
            self.planners[name] = Planner(self.robot(name), grid=self.p["grid"] or None)
        return self.planners[name]

    def build(self, goal, cancel: threading.Event | None = None) -> executed_plan.ExecutedPlan:
        """Plan the goal (or replay its gait_json) into the executed cycles (0 cycles: the paper's 5)."""
        req = PlanRequest.from_fields(goal, {"cycles": DEFAULT_EXECUTE_CYCLES,
                                             "trajectory_dt": self.p["trajectory_dt"]})
        name = req.robot or self.p["robot"]
        if goal.gait_json:
            robot = self.robot(name)
            res = executed_plan.result_from_json(robot, goal.gait_json)
            return executed_plan.build_execution(robot, res, req.cycles, req.cycle_period_s, req.switch_duration_s,
                                             req.trajectory_dt)
        p = self.planner(name)  # a path search's progress goes to the ROS log
        res = p.plan(req, cancel, progress=self.get_logger().info)
        if req.verify:  # played in the MuJoCo world and repaired there before anything moves (not cancellable)
            from contact_planner.physics.repair import verify_and_repair  # deferred: mujoco

            res = verify_and_repair(p, res, self.p["repair_evaluations"], progress=self.get_logger().info)
            self.get_logger().info(f"execute_gait: MuJoCo {res.verified_text()}")
        return executed_plan.build_execution(p.robot, res)

    # ------------------------------------------------------------------ action
    def on_goal(self, _goal) -> GoalResponse:
        with self._cond:
            if self._stopping:
                self.get_logger().warn("execute_gait: goal rejected: executor_node is shutting down")
                return GoalResponse.REJECT
            if self._busy:
                self.get_logger().warn("execute_gait: goal rejected: another goal is running (one goal at a time, "
                                       "no preemption: cancel the running goal first)")
                return GoalResponse.REJECT
            self._busy = True
        return GoalResponse.ACCEPT

    def on_cancel(self, _goal_handle) -> CancelResponse:
        with self._cond:
            if self._goal is not None:
                self._goal.cancel.set()
            self._cond.notify_all()
        return CancelResponse.ACCEPT

    def on_stop_request(self) -> Callable[[], bool]:
        """node_main.run_node at SIGINT / SIGTERM: cancel the running goal (the robot stopped, the goal
        answered); returns what says the node is still busy with it."""
        with self._cond:
            self._stopping = True
            if self._goal is not None:
                self._goal.shutdown = True
                self._goal.cancel.set()
                self.get_logger().warn("shutting down: cancelling the running goal")
            self._cond.notify_all()
        return lambda: self._busy or time.monotonic() - self._idle_since < FLUSH_S

    def execute(self, goal_handle):
        ctl = _Goal()
        with self._cond:
            self._goal = ctl
            if self._stopping:
                ctl.shutdown = True
                ctl.cancel.set()
        try:
            return self._execute(goal_handle, ctl)
        except Exception as exc:  # noqa: BLE001 - a bug must not kill the node; report it as internal
            self.get_logger().error(f"execute_gait: internal error:\n{traceback.format_exc()}")
            if ctl.sent:
                self._stop(ctl)
            if goal_handle.is_active:
                goal_handle.abort()
            return ExecuteGait.Result(success=False, message=f"internal error ({type(exc).__name__}, logged by "
                                                             f"executor_node)")
        finally:
            with self._cond:
                self._busy = False
                self._goal = None
                self._rec = None
                self._idle_since = time.monotonic()

    def _end(self, goal_handle, ctl: _Goal, result, kind: str):
        """Answer the goal: succeed, canceled (a client's cancel) or abort (a failure, or the shutdown)."""
        if kind == "finished" and result.success:
            goal_handle.succeed()
        elif kind == "canceled" and goal_handle.is_cancel_requested and not ctl.shutdown:
            goal_handle.canceled()
        else:
            goal_handle.abort()
        text = f"execute_gait {result.gait_id or '(not sent)'}: {result.message}"
        if result.success:
            self.get_logger().info(text)
        else:
            self.get_logger().warn(text)
        return result

    def _cancelled_text(self, ctl: _Goal, when: str) -> str:
        head = "executor_node shutting down: goal cancelled" if ctl.shutdown else "canceled"
        return f"{head} {when}"

    def _execute(self, goal_handle, ctl: _Goal):
        goal = goal_handle.request
        result = ExecuteGait.Result()
        ex, kind = self._plan_goal(goal_handle, ctl, result)
        if ex is None:
            return self._end(goal_handle, ctl, result, kind)
        stamp = self.get_clock().now().to_msg()
        gid = stamp_id(stamp)
        g = ex.result.gait
        result.gait_id, result.objective = gid, float(g.objective)
        result.gait_json = "" if goal.gait_json else ex.gait_json()  # a replayed gait is not echoed back
        result.predicted = cycle_msg(gid, 0, g.predicted.to_dict(), g.predicted.to_dict(), stamp, True, "prediction")
        run = _Heard(gid)
        with self._cond:
            self._runs = {gid: run}
        if not self._driver_matched(self.p["status_timeout_s"], ctl):
            if ctl.cancel.is_set():
                result.message = self._cancelled_text(ctl, "before the trajectory was sent: nothing was sent")
                return self._end(goal_handle, ctl, result, "canceled")
            result.message = ("no driver: nothing subscribes to joint_trajectory or publishes execution_status "
                              "(is driver_node running?)")
            return self._end(goal_handle, ctl, result, "failed")
        ctl.measuring = self.count_publishers(self.sub_cycles.topic_name) > 0
        if not self._send(ex, stamp, ctl):
            result.message = self._cancelled_text(ctl, "after planning: nothing was sent to the driver")
            return self._end(goal_handle, ctl, result, "canceled")
        self.get_logger().info(f"execute_gait {gid}: {ex.cycles} cycles of {g.robot} {g.direction}, "
                               f"{ex.duration_s:.1f} s, {len(ex.trajectory.times)} set-points"
                               + ("" if ctl.measuring else "; nothing publishes gait_evaluation yet"))
        outcome = self._follow(goal_handle, ex, run, ctl)
        measuring = ctl.measuring or bool(run.measured)
        # the offline simulation after the run (never competes with the bus while it moves); not after a failure
        # or at shutdown, whose answer it would delay by a second or more
        if outcome.kind != "failed" and not ctl.shutdown:
            sim = executed_plan.simulate_execution(ex)
            result.simulated = [cycle_msg(gid, k, s, p, stamp, True, "offline simulation")
                                for k, (s, p) in enumerate(zip(sim, ex.predicted, strict=True))]
        with self._cond:
            result.measured = [run.measured[k] for k in sorted(run.measured) if k < ex.cycles]
            rec, self._rec = self._rec, None
        if rec is not None and not ctl.shutdown:  # at shutdown the goal's answer comes first
            self._write_record(rec, ex, goal, gid, stamp, run)
        self._conclude(result, ex, outcome, ctl, measuring)
        return self._end(goal_handle, ctl, result, outcome.kind)

    def _plan_goal(self, goal_handle, ctl: _Goal, result) -> tuple[executed_plan.ExecutedPlan | None, str]:
        """The goal's plan, with "planning" feedback meanwhile: (plan, ""), or (None, "canceled" / "failed") with
        result.message saying why."""
        planning_done = threading.Event()
        reporter = threading.Thread(target=self._planning_feedback,
                                    args=(goal_handle, time.monotonic(), planning_done), daemon=True)
        reporter.start()
        try:
            return self.build(goal_handle.request, ctl.cancel), ""
        except PlanningCancelled:
            result.message = self._cancelled_text(ctl, "while planning: nothing was sent to the driver")
            return None, "canceled"
        except (PlanningError, RobotConfigError, ValueError) as exc:
            result.message = f"bad goal: {exc}"
            return None, "failed"
        finally:
            planning_done.set()
            reporter.join(1.0)

    def _send(self, ex: executed_plan.ExecutedPlan, stamp: Time, ctl: _Goal) -> bool:
        """Send the plan and its trajectory (the run record started with the servos' last reading); False,
        nothing sent, when the goal was cancelled first. A cancel from here on finds the trajectory sent."""
        with self._cond:
            if ctl.cancel.is_set():
                return False
            ctl.sent = True
            if self.p["record_dir"]:
                self._rec = _Recording()
                js = self._joints  # the servos' last reading before the run: its start has one
                if js is not None:
                    self._rec.joints.append((time_s(js.header.stamp) or self.now_s(), list(js.name),
                                             [float(v) for v in js.position]))
            self.pub_plan.publish(gait_plan_msg(ex, stamp))
            ctl.trajectory = trajectory_msg(ex.trajectory, stamp)
            self.pub_traj.publish(ctl.trajectory)
        return True

    def _conclude(self, result, ex: executed_plan.ExecutedPlan, outcome: _Outcome, ctl: _Goal,
                  measuring: bool) -> None:
        """The result's success and message from the run's outcome and its measured cycles."""
        valid = [m for m in result.measured if m.valid]
        invalid = [m for m in result.measured if not m.valid]
        missing = ex.cycles - len(result.measured)
        counts = (f"measured {len(valid)} valid, {len(invalid)} invalid, {missing} not reported of {ex.cycles} cycles"
                  + (f" (cycle {invalid[0].cycle_index}: {invalid[0].reason})" if invalid else "")
                  + (f"; capture stopped: {ctl.capture}" if ctl.capture else ""))
        verified = f"; planned and played in MuJoCo: {ex.result.verified_text()}" if ex.result.verified else ""
        if outcome.kind == "finished":
            if not measuring and not self.p["require_measurement"]:
                result.success = True
                result.message = f"{ex.cycles} cycles executed, not measured (nothing publishes gait_evaluation)"
            else:
                result.success = len(valid) == ex.cycles
                result.message = (f"{ex.cycles} cycles executed; {counts}" if measuring else
                                  f"{ex.cycles} cycles executed, not measured: nothing publishes gait_evaluation "
                                  f"(require_measurement is true)")
            result.message += verified
        elif outcome.kind == "canceled":
            result.message = f"{self._cancelled_text(ctl, outcome.message)}; {counts}"
        else:
            result.message = f"{outcome.message}; {counts}"

    def _write_record(self, rec: _Recording, ex: executed_plan.Execution, goal, gid: str, stamp: Time,
                      run: _Heard) -> None:
        """The goal's run record in a new folder under record_dir; a failure is logged, never the goal's."""
        try:
            r = run_record_of(rec, ex, goal, gid, stamp, run, self.record_evaluation)
            folder = rr.write_run(r, rr.record_folder(self.p["record_dir"], r.label))
            self.get_logger().info(f"execute_gait {gid}: run record {folder} ({len(r.joint_t)} joint states, "
                                   f"{len(r.pose_t)} poses, {len(r.cycles)} evaluated cycles)")
        except Exception:  # noqa: BLE001 - a record that cannot be written must not fail the goal
            self.get_logger().error(f"execute_gait {gid}: run record not written:\n{traceback.format_exc()}")

    def _planning_feedback(self, goal_handle, t0: float, done: threading.Event) -> None:
        """"planning" feedback every FEEDBACK_S until the plan is made (elapsed_s: planning time, s)."""
        while True:
            goal_handle.publish_feedback(ExecuteGait.Feedback(state="planning", elapsed_s=time.monotonic() - t0,
                                                              tracking_error_rad=NAN))
            if done.wait(FEEDBACK_S):
                return

    def _driver_matched(self, timeout: float, ctl: _Goal) -> bool:
        """Wait until a driver subscribes to joint_trajectory and publishes execution_status (discovery)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end and not ctl.cancel.is_set():
            if self.pub_traj.get_subscription_count() > 0 and self.count_publishers(self.sub_status.topic_name) > 0:
                return True
            time.sleep(0.05)
        return False

    def _wait(self, pred, timeout: float, ctl: _Goal, silence: bool = True) -> tuple[object, str]:
        """Wait for pred() under the condition: (its value, ''), or (None, why): 'cancel', 'timeout' or, with
        `silence`, the driver's silence (`_silence`)."""
        end = time.monotonic() + timeout
        with self._cond:
            while True:
                v = pred()
                if v:
                    return v, ""
                if ctl.cancel.is_set():
                    return None, "cancel"
                quiet = self._silence() if silence else ""
                if quiet:
                    return None, quiet
                left = end - time.monotonic()
                if left <= 0:
                    return None, "timeout"
                self._cond.wait(min(left, 0.1))

    def _cancel(self, run: _Heard, ctl: _Goal, when: str) -> _Outcome:
        """Stop the robot for a cancel (or shutdown) and wait for the driver to say it stopped."""
        S = ExecutionStatus
        said = self._stop(ctl)
        wait = SHUTDOWN_STOP_WAIT_S if ctl.shutdown else self.p["status_timeout_s"]
        end, _ = self._wait(lambda: run.last(S.STOPPED, S.ABORTED, S.FINISHED), wait, _Goal())
        driver = f"the driver {STATE_NAMES[end.state]} the trajectory" if isinstance(end, ExecutionStatus) else \
            "the driver did not confirm the stop"
        return _Outcome("canceled", f"{when}: robot stopped ({said}; {driver})")

    def _follow(self, goal_handle, ex: executed_plan.ExecutedPlan, run: _Heard, ctl: _Goal) -> _Outcome:
        """Follow the driver through one trajectory (ACCEPTED, the approach, STARTED, cycles, FINISHED)."""
        first = self._accepted(run, ctl)
        if isinstance(first, _Outcome):
            return first
        started = self._approach(goal_handle, run, ctl, first)
        if isinstance(started, _Outcome):
            return started
        return self._moving(goal_handle, ex, run, ctl, time_s(started.start_stamp))

    def _accepted(self, run: _Heard, ctl: _Goal) -> ExecutionStatus | _Outcome:
        """The driver's ACCEPTED status, or the outcome: rejected, silent, cancelled."""
        S = ExecutionStatus
        timeout = self.p["status_timeout_s"]
        end = time.monotonic() + timeout
        while True:
            # discovery can report a driver whose subscription is not matched yet (or one killed a moment
            # ago, whose endpoints outlive it until their lease ends): resend the same trajectory, which the
            # driver does not restart, until it answers. Its silence does not count before its first answer:
            # a driver started again since the last goal, not yet discovered, has status_timeout_s to answer
            first, why = self._wait(lambda: run.last(S.ACCEPTED, S.REJECTED),
                                    min(RESEND_S, max(end - time.monotonic(), 0.0)), ctl, silence=False)
            if why != "timeout" or time.monotonic() >= end or ctl.trajectory is None:
                break
            with self._cond:
                self.pub_traj.publish(ctl.trajectory)
            ctl.resent += 1
        if ctl.resent:
            self.get_logger().info(f"execute_gait {run.gait_id}: trajectory resent {ctl.resent} times before the "
                                   f"driver answered" if first else
                                   f"execute_gait {run.gait_id}: trajectory resent {ctl.resent} times, no answer")
        if why == "cancel":
            return self._cancel(run, ctl, "before the driver accepted the trajectory")
        if not isinstance(first, ExecutionStatus):
            self._stop(ctl, silent=why != "timeout")
            return _Outcome("failed", why if why != "timeout" else
                            f"the driver did not acknowledge the trajectory on execution_status within {timeout:g} s "
                            f"(is driver_node running?)")
        if first.state == S.REJECTED:
            return _Outcome("failed", f"the driver rejected the gait: {first.message}")
        return first

    def _approach(self, goal_handle, run: _Heard, ctl: _Goal, first: ExecutionStatus) -> ExecutionStatus | _Outcome:
        """The approach: progress feedback until the driver's STARTED status (returned), or the outcome: ended
        before it started, silent, late, cancelled."""
        S = ExecutionStatus
        timeout = self.p["status_timeout_s"]
        t_acc = time.monotonic()
        started = None
        while started is None:
            if run.last(S.STARTED) is None:
                goal_handle.publish_feedback(ExecuteGait.Feedback(
                    state="approaching", elapsed_s=time.monotonic() - t_acc - first.approach_s,
                    tracking_error_rad=self.tracking_error(None, 0.0)))
            left = t_acc + first.approach_s + timeout - time.monotonic()
            started, why = self._wait(lambda: run.last(S.STARTED, S.ABORTED, S.STOPPED, S.FINISHED),
                                      min(FEEDBACK_S, max(left, 0.0)), ctl)
            if why == "cancel":
                return self._cancel(run, ctl, "during the approach")
            if why and why != "timeout":
                self._stop(ctl, silent=True)
                return _Outcome("failed", f"during the approach, {why}")
            if started is None and left <= 0:
                self._stop(ctl)
                return _Outcome("failed", f"the driver did not start the trajectory within {first.approach_s:.1f} s "
                                          f"of approach + {timeout:g} s")
        assert isinstance(started, ExecutionStatus)
        if started.state != S.STARTED:
            return _Outcome("failed", f"the driver {STATE_NAMES[started.state]} the trajectory before it started"
                                      + (f": {started.message}" if started.message else " (no reason given)"))
        return started

    def _moving(self, goal_handle, ex: executed_plan.ExecutedPlan, run: _Heard, ctl: _Goal, t0: float) -> _Outcome:
        """From STARTED (at t0, s) to the driver's end: feedback per cycle and progress, the measurements
        awaited after FINISHED; the outcome."""
        S = ExecutionStatus
        timeout = self.p["status_timeout_s"]
        sent, last_progress = 0, time.monotonic()
        deadline = time.monotonic() + ex.duration_s + timeout
        while True:
            end, why = self._wait(lambda: run.last(S.FINISHED, S.ABORTED, S.STOPPED), 0.1, ctl)
            if why == "cancel":
                return self._cancel(run, ctl, f"after {sent} of {ex.cycles} cycles")
            if why and why != "timeout":
                self._stop(ctl, silent=True)
                return _Outcome("failed", f"after {sent} of {ex.cycles} cycles, {why}")
            sent = self._feedback(goal_handle, ex, run, ctl, t0, sent)
            if isinstance(end, ExecutionStatus):
                break
            if time.monotonic() - last_progress >= FEEDBACK_S:
                last_progress = time.monotonic()
                elapsed = self.now_s() - t0
                goal_handle.publish_feedback(ExecuteGait.Feedback(
                    cycle_index=sent, elapsed_s=float(elapsed), state="moving",
                    tracking_error_rad=self.tracking_error(ex, elapsed)))
            if time.monotonic() > deadline:
                self._stop(ctl)
                return _Outcome("failed", f"the driver did not finish the trajectory within "
                                          f"{ex.duration_s + timeout:.1f} s")
        if end.state != S.FINISHED:
            return _Outcome("failed", f"the driver {STATE_NAMES[end.state]} the trajectory: "
                                      f"{end.message or 'no reason given'}")
        if ctl.measuring:
            self._wait(lambda: len(run.measured) >= ex.cycles, self.p["measure_timeout_s"], ctl)
        self._feedback(goal_handle, ex, run, ctl, t0, sent, final=True)
        return _Outcome("finished")

    def now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _capture_stopped(self, goal_handle, ctl: _Goal, why: str, cycles_done: int, elapsed: float) -> None:
        if ctl.capture:
            return
        ctl.capture = why
        self.get_logger().warn(f"execute_gait: capture stopped: {why}")
        goal_handle.publish_feedback(ExecuteGait.Feedback(cycle_index=cycles_done, elapsed_s=float(elapsed),
                                                          state=f"capture stopped: {why}", tracking_error_rad=NAN))

    def _feedback(self, goal_handle, ex, run: _Heard, ctl: _Goal, t0: float, sent: int, final: bool = False) -> int:
        """Feedback for each cycle completed since the last: its measurement, or once it is overdue none."""
        elapsed = self.now_s() - t0
        with self._cond:
            measured = dict(run.measured)
        wait = self.p["measure_timeout_s"]
        ends = ex.cycle_start_s[1:]
        evaluators = self.count_publishers(self.sub_cycles.topic_name)
        if not ctl.measuring and (evaluators or measured):  # an evaluation discovered after the start
            ctl.measuring = True
        measuring = ctl.measuring
        if measuring and not ctl.capture and evaluators == 0:
            self._capture_stopped(goal_handle, ctl, "nothing publishes gait_evaluation any more (evaluation_node "
                                                    "gone)", sent, elapsed)
        while sent < ex.cycles:
            ended = elapsed >= ends[sent] or final
            if not ended:
                break
            m = measured.get(sent)
            overdue = final or not measuring or ctl.capture or elapsed >= ends[sent] + wait
            if m is None and not overdue:
                break
            if measuring and m is None:
                self._capture_stopped(goal_handle, ctl, f"cycle {sent} was not reported by the evaluation", sent,
                                      elapsed)
            elif m is not None and not m.valid and "no motion-capture poses" in m.reason:
                self._capture_stopped(goal_handle, ctl, f"cycle {sent}: {m.reason}", sent, elapsed)
            fb = ExecuteGait.Feedback(cycle_index=sent + 1, elapsed_s=float(elapsed),
                                      tracking_error_rad=self.tracking_error(ex, elapsed),
                                      state="finished" if final and sent + 1 == ex.cycles else "running")
            if m is not None:
                fb.has_measurement, fb.last_cycle = True, m
            goal_handle.publish_feedback(fb)
            sent += 1
        return sent

    def tracking_error(self, ex: executed_plan.ExecutedPlan | None, elapsed: float) -> float:
        """max |set-point(elapsed) - reported position| over the trajectory's joints (rad); NaN without states
        (or without a trajectory: during the approach the driver's own ramp is the set-point)."""
        js = self._joints
        if js is None or ex is None:
            return NAN
        tr = ex.trajectory
        t = min(max(elapsed, 0.0), float(tr.times[-1]))
        have = dict(zip(js.name, js.position, strict=False))
        err = [abs(float(np.interp(t, tr.times, tr.positions[:, j])) - have[n])
               for j, n in enumerate(tr.joint_names) if n in have]
        return float(max(err)) if err else NAN

    def _stop(self, ctl: _Goal, silent: bool = False) -> str:
        """Stop the robot: the driver's stop service, or an empty trajectory when it has none; what was done.

        silent (the driver stopped reporting): the empty trajectory at once, which a stalled driver takes
        when it resumes (a service call to a dead driver would only wait)."""
        wait = SHUTDOWN_STOP_WAIT_S if ctl.shutdown else 1.0
        if not silent and self.stop_client.wait_for_service(timeout_sec=wait):
            done = threading.Event()
            fut = self.stop_client.call_async(Trigger.Request())
            fut.add_done_callback(lambda _f: done.set())
            if done.wait(SHUTDOWN_STOP_WAIT_S if ctl.shutdown else 3.0) and fut.result() is not None:
                self.get_logger().info(f"driver stop: {fut.result().message}")
                return "the driver's stop service answered"
            self.stop_client.remove_pending_request(fut)
        if silent:
            self.get_logger().warn("the driver is silent: publishing an empty trajectory (a stop when it resumes)")
        else:
            self.get_logger().warn("driver stop service unanswered: publishing an empty trajectory")
        self.pub_traj.publish(JointTrajectory())
        return "an empty trajectory was published" + ("" if silent else " (stop service unanswered)")


def main(args=None) -> None:
    sys.exit(run_node(ExecutorNode, args, threads=4))


if __name__ == "__main__":
    main()
