"""planner_node: the /plan_gait service (fast plans) and the plan_gait_long action (plans of minutes).

A thin ROS adapter: request -> `PlanRequest` -> `Planner.plan` -> `executed_plan.build_execution`.
/plan_gait plans only (with `verify`, also plays the executed cycles in the MuJoCo world, repairs a plan that
tips or turns there (physics.repair, `repair_evaluations`) and answers MuJoCo's mean cycle as `expected_*`),
unless `publish`: then the GaitPlan goes out on `planned_gait` (transient local) and the trajectory on
`joint_trajectory` (both stamped with the gait id) and THE DRIVER EXECUTES IT (the robot moves); the
response leaves the trajectory and gait JSON out unless `full_response`. Path
"optimise" (a free-path search of `budget` evaluations, minutes) is refused there with the reason: it runs on the
`plan_gait_long` action (PlanGaitLong), in a worker process of its own (`planner_pool.LongPlan`) under
its own callback group, with feedback (the best value so far, the time left), its progress in the ROS log,
and cancel (the result is the best gait so far). One long goal at a time (a second is rejected, the reason
logged); a fast /plan_gait meanwhile keeps its latency (benchmarks/bench_plan_latency.py).

Serves only the robots of the `robots` parameter (loaded at start-up; a request names one, never a
file). Their atlases are built or loaded in the background (`preload`, `planner_pool`); a request
for a robot whose atlas is not ready is answered at once with success false and
"atlas for centipede building: 40 % done", and the parameter services answer throughout (the plan
service has its own callback group on node_main's multi-threaded executor). A planned trajectory is
checked with the driver's own rules (`hexapod_driver.motion.validate_trajectory` after the message
round trip) before the answer says success. Any exception is answered (success false) and logged.
Parameters: see PARAMS (descriptors with ranges; read-only ones cannot change on a running node).
"""

from __future__ import annotations

import json
import math
import sys
import threading
import time
import traceback

from rcl_interfaces.msg import SetParametersResult
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from trajectory_msgs.msg import JointTrajectory

from contact_planner.core.robot import MAX_GRID, RobotConfigError
from contact_planner.execution.executed_plan import build_execution
from contact_planner.planning.planner_pool import LONG_PLAN_NICE, AtlasBuilding, LongPlan, PlannerPool, load_robot_set
from contact_planner.planning.request import (
    DEFAULT_BUDGET,
    DEFAULT_BUDGET_S,
    DEFAULT_REPAIR_EVALUATIONS,
    MAX_DT,
    MAX_REPAIR_EVALUATIONS,
    MIN_DT,
    PlanningError,
    PlanRequest,
)
from contact_planner.ros.messages import gait_plan_msg, gait_plan_qos, stamp_id, trajectory_msg
from contact_planner_interfaces.action import PlanGaitLong
from contact_planner_interfaces.msg import GaitPlan
from contact_planner_interfaces.srv import PlanGait
from hexapod_driver import node_params
from hexapod_driver.config import DriverConfig, DriverConfigError, load_driver_config
from hexapod_driver.motion import TrajectoryError, validate_trajectory
from hexapod_driver.node_main import run_node
from hexapod_driver.node_params import BOOL, FLOAT, INT, STRING, STRINGS, Param
from hexapod_driver.robot_file import quote
from hexapod_driver.trajectory_msg import from_msg

SUBSCRIBER_WAIT_S = 2.0  # with publish: wait this long for a trajectory subscriber to match
FEEDBACK_S = 1.0  # plan_gait_long: feedback at least this often (and at every better gait)
THREADS = 4  # executor threads: /plan_gait, a long goal's execute, the action's goal/cancel and parameters

PARAMS = {
    "robots": Param(["hexapod", "centipede"], STRINGS,
                    "robots served: package robot names, robot YAML paths or directories of YAMLs; a request "
                    "may name only these", live=False),
    "robot": Param("hexapod", STRING, "the robot of requests that name none (one of robots)"),
    "preload": Param(True, BOOL, "build or load every robot's atlas at start-up, in the background",
                     live=False),
    "grid": Param(0, INT, "atlas grid points per axis (0: each robot's default, else at least 5); "
                  "a change builds the atlases anew", 0, MAX_GRID),
    "trajectory_dt": Param(0.02, FLOAT, "trajectory set-point spacing (s)", MIN_DT, MAX_DT),
    "report_true_model": Param(False, BOOL, "also simulate each fast-model plan's cycle on the full "
                               "quasi-static model (in gait_json; about 0.15 s per plan on the hexapod)"),
    "long_plan_nice": Param(LONG_PLAN_NICE, INT, "niceness added to a plan_gait_long worker process (0..19: "
                            "higher keeps the fast plans' latency, lower gives the search more CPU on a loaded "
                            "machine)", 0, 19),
    "repair_evaluations": Param(DEFAULT_REPAIR_EVALUATIONS, INT, "with verify: MuJoCo candidates a repair may play "
                                "to straighten a plan that turns in MuJoCo (physics.repair; about 0.7 s each on the "
                                "hexapod; 0: only the stable re-plan of a plan that tips)", 0,
                                MAX_REPAIR_EVALUATIONS),
    "planner_cache": Param(4, INT, "ready planners kept (robot x grid; least recently used dropped)", 1, 32,
                           live=False),
}


class PlannerNode(Node):
    def __init__(self):
        super().__init__("planner_node")
        self.p = node_params.declare(self, PARAMS)
        log = self.get_logger()
        self.robots = load_robot_set(self.p["robots"], log=log.error)
        if self.p["robot"] not in self.robots:
            log.warn(f"parameter robot {quote(self.p['robot'])} is not served: requests must name a robot")
        self.driver_cfg: dict[str, DriverConfig | None] = {}
        for name, robot in self.robots.items():
            try:
                self.driver_cfg[name] = load_driver_config(robot.source)
            except (DriverConfigError, ValueError, OSError):
                self.driver_cfg[name] = None  # no servo map: nothing the driver could run
        self.pool = PlannerPool(self.robots, self.p["planner_cache"], log=log.info)
        self.add_on_set_parameters_callback(self.on_set_parameters)
        self.add_post_set_parameters_callback(self.after_set_parameters)
        self.pub = self.create_publisher(JointTrajectory, "joint_trajectory", 10)
        self.pub_plan = self.create_publisher(GaitPlan, "planned_gait", gait_plan_qos())
        srv = self.create_service(PlanGait, "plan_gait", self.on_plan, callback_group=MutuallyExclusiveCallbackGroup())
        self._long_lock = threading.Lock()
        self._long_busy = False
        self._long_plan: LongPlan | None = None
        self.long = ActionServer(self, PlanGaitLong, "plan_gait_long", execute_callback=self.on_long,
                                 goal_callback=self.on_long_goal, cancel_callback=lambda _: CancelResponse.ACCEPT,
                                 callback_group=ReentrantCallbackGroup())
        if self.p["preload"]:
            order = self.pool.preload(self.pool.names(), self.p["grid"], first=self.p["robot"])
            log.info(f"atlases queued: {', '.join(order)} (the default robot first, then cached ones)")
        log.info(f"serving {srv.srv_name} and plan_gait_long for {', '.join(self.pool.names()) or 'no robots'}"
                 + (" (atlases loading in the background)" if self.p["preload"] else ""))

    # ------------------------------------------------------------ parameters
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
            if prm.name == "grid" and 0 < v < 5:
                return SetParametersResult(successful=False, reason=f"grid must be 0 or at least 5, got {v}")
            if prm.name == "robot" and v not in self.robots:
                return SetParametersResult(successful=False, reason=f"robot {quote(v)} is not served (robots: "
                                                                    f"{', '.join(self.pool.names())})")
        return SetParametersResult(successful=True)

    def after_set_parameters(self, params) -> None:
        for prm in params:
            if prm.name in PARAMS:
                self.p[prm.name] = node_params.check(prm.name, PARAMS[prm.name], prm.value)[0]
                if prm.name == "grid" and self.p["preload"]:
                    self.pool.preload(self.pool.names(), self.p["grid"], first=self.p["robot"])

    # ------------------------------------------------------------ service
    def check_with_driver(self, robot: str, traj: JointTrajectory) -> str:
        """'' if the driver would run this trajectory message; raises TrajectoryError with its reason."""
        cfg = self.driver_cfg.get(robot)
        if cfg is None:
            return "; no servo map: not checked against the driver"
        names, times, positions = from_msg(traj)
        validate_trajectory(names, times, positions, cfg)
        return ""

    def on_plan(self, req: PlanGait.Request, resp: PlanGait.Response) -> PlanGait.Response:
        log = self.get_logger()
        try:
            robot, res, ex, stamp, traj, note = self._plan_fast(req)
        except AtlasBuilding as exc:
            resp.success, resp.message = False, str(exc)
            log.info(f"plan_gait: {exc}")
            return resp
        except TrajectoryError as exc:
            resp.success, resp.message = False, f"the driver would refuse the planned trajectory: {exc}"
            log.error(f"plan_gait: {resp.message}")
            return resp
        except (RobotConfigError, PlanningError) as exc:
            resp.success, resp.message = False, str(exc)
            log.warn(f"plan_gait refused: {exc}")
            return resp
        except Exception:  # a bug, not a bad request (MemoryError included): answer and keep serving
            resp.success, resp.message = False, "internal error (logged by planner_node)"
            log.error(f"plan_gait internal error:\n{traceback.format_exc()}")
            return resp
        g = res.gait
        resp.success, resp.message = True, f"{len(g.switch_indices)} switches, solver {g.solver}{note}"
        fill_gait(resp, g, robot.body_length)
        resp.gait_id = stamp_id(stamp)
        fill_verified(resp, res.verified)
        if res.verified is not None:
            resp.message += f"; MuJoCo {res.verified_text()}"
        if req.publish:
            resp.message += self._publish(ex, traj, stamp)
        if not req.publish or req.full_response:
            resp.gait_json = ex.gait_json()
            resp.trajectory = traj
        log.info(f"planned {g.robot} {g.direction}: {resp.message}, predicted "
                 f"({resp.dx_bl:+.3f}, {resp.dy_bl:+.3f}) BL, {resp.dtheta_rad:+.3f} rad per cycle")
        return resp

    def _plan_fast(self, req: PlanGait.Request):
        """/plan_gait's plan: the request, the plan (verified and repaired in MuJoCo when asked), its execution
        and trajectory message checked with the driver's rules; (robot, result, execution, stamp, trajectory,
        note).
        Raises the refusals on_plan answers."""
        request = PlanRequest.from_fields(req, {"trajectory_dt": self.p["trajectory_dt"],
                                                "report_true_model": self.p["report_true_model"]})
        if request.path.strip() == "optimise":
            raise PlanningError("path: 'optimise' is a search of minutes (budget); /plan_gait serves the fast "
                                "plans: send it to the plan_gait_long action (feedback, cancel with the best so "
                                "far)")
        name = request.robot or self.p["robot"]
        p = self.pool.get(name, self.p["grid"])
        res = p.plan(request, progress=self.get_logger().info)
        if request.verify:  # the executed cycles in the MuJoCo world (about 0.7 s on the hexapod), repaired
            from contact_planner.physics.repair import verify_and_repair  # deferred: mujoco

            res = verify_and_repair(p, res, self.p["repair_evaluations"], progress=self.get_logger().info)
        ex = build_execution(p.robot, res)
        stamp = self.get_clock().now().to_msg()
        traj = trajectory_msg(ex.trajectory, stamp)
        note = self.check_with_driver(name, traj)
        return p.robot, res, ex, stamp, traj, note

    def _publish(self, ex, traj: JointTrajectory, stamp) -> str:
        """The GaitPlan first (transient local, so the evaluation knows the cycles it starts), then the
        trajectory (THE DRIVER EXECUTES IT); a note for the answer when nobody subscribes."""
        self.pub_plan.publish(gait_plan_msg(ex, stamp))
        # a volatile topic: a driver discovered but not yet matched would miss it (just after start-up)
        deadline = time.monotonic() + SUBSCRIBER_WAIT_S
        while self.pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.02)
        self.pub.publish(traj)
        if self.pub.get_subscription_count() == 0:
            return f"; nobody subscribes to {self.pub.topic_name}: the trajectory went nowhere"
        return ""

    # ------------------------------------------------------------ long plans (action)
    def on_long_goal(self, goal) -> GoalResponse:
        with self._long_lock:
            if self._long_busy:
                self.get_logger().warn("plan_gait_long: goal rejected: a long plan is running (one at a time; "
                                       "cancel it or wait for its result)")
                return GoalResponse.REJECT
            self._long_busy = True
        return GoalResponse.ACCEPT

    def on_long(self, goal_handle) -> PlanGaitLong.Result:
        try:
            return self._run_long(goal_handle)
        finally:
            with self._long_lock:
                self._long_busy = False

    def _run_long(self, goal_handle) -> PlanGaitLong.Result:
        log = self.get_logger()
        result = PlanGaitLong.Result()
        t0 = time.monotonic()
        try:
            request = PlanRequest.from_fields(goal_handle.request, {"trajectory_dt": self.p["trajectory_dt"]})
            name = request.robot or self.p["robot"]
            p = self.pool.get(name, self.p["grid"])  # the atlas is ready (cached): the worker loads it
        except Exception as exc:  # PlanningError, AtlasBuilding, RobotConfigError: the reason
            result.message = str(exc) if isinstance(exc, (PlanningError, RobotConfigError)) else \
                f"internal error: {type(exc).__name__} (logged by planner_node)"
            log.warn(f"plan_gait_long refused: {result.message}")
            goal_handle.abort()
            return result
        budget = (request.budget_s or DEFAULT_BUDGET_S) if request.path.strip() == "optimise" else math.nan  # the cap
        try:
            post = None
            if request.verify:  # played and repaired in MuJoCo by the worker, after the plan
                from functools import partial

                from contact_planner.physics.repair import verify_and_repair  # deferred: mujoco

                post = partial(verify_and_repair, evaluations=self.p["repair_evaluations"])
            lp = LongPlan(p.robot, len(p.atlas.ax1), request, nice=self.p["long_plan_nice"], post=post)
        except Exception as exc:  # no worker process (out of memory, process limit): the reason, keep serving
            result.message = f"could not start the planning process: {type(exc).__name__}: {quote(exc, 200)}"
            log.error(f"plan_gait_long: {result.message}")
            goal_handle.abort()
            return result
        self._long_plan = lp
        log.info(f"plan_gait_long: {name} {request.direction}, path {request.path or 'default'}"
                 + (f", budget {request.budget or DEFAULT_BUDGET} evaluations, capped at {budget:.0f} s"
                    if math.isfinite(budget) else ""))
        try:
            done = self._follow_long(goal_handle, lp, t0, budget, p.robot.body_length)
        finally:
            self._long_plan = None
            lp.close()
        return self._finish_long(goal_handle, result, done, t0, p.robot.body_length)

    def _follow_long(self, goal_handle, lp: LongPlan, t0: float, budget: float, body_length: float):
        """The worker's events until its last (returned): log lines and better gaits as feedback (at least every
        FEEDBACK_S), a cancel (or the node's shutdown) passed on to the worker."""
        log = self.get_logger()
        fb = PlanGaitLong.Feedback(stage="starting", time_left_s=budget, best_along_bl=math.nan,
                                   best_along_m=math.nan)
        done = None
        last_fb = 0.0
        while done is None:
            if goal_handle.is_cancel_requested:
                lp.cancel()
            if not rclpy_ok(self):
                lp.cancel()
            changed = False
            for ev in lp.events(0.2):
                if ev.kind == "log":
                    log.info(f"plan_gait_long: {ev.text}")
                    fb.message = ev.text[:200]
                    fb.stage = ("searching" if "[path search" in ev.text else
                                "refining" if "[path refine" in ev.text else "planning")
                elif ev.kind == "best":
                    fb.has_best, fb.best_along_bl = True, ev.along_bl
                    fb.best_along_m = ev.along_bl * body_length
                    changed = True
                else:
                    done = ev
            now = time.monotonic()
            if done is None and (changed or now - last_fb >= FEEDBACK_S):
                fb.elapsed_s = now - t0
                fb.time_left_s = max(0.0, budget - fb.elapsed_s) if math.isfinite(budget) else math.nan
                if fb.stage == "starting" and fb.elapsed_s > 1.0:
                    fb.stage = "planning"
                goal_handle.publish_feedback(fb)
                last_fb = now
        return done

    def _finish_long(self, goal_handle, result: PlanGaitLong.Result, done, t0: float,
                     body_length: float) -> PlanGaitLong.Result:
        """The goal's end from the worker's last event: succeeded (or cancelled with the best gait so far) with
        the gait, else aborted or cancelled with the reason."""
        log = self.get_logger()
        result.cancelled = bool(done.cancelled)
        res = done.result
        if res is None:
            result.message = done.text
            log.warn(f"plan_gait_long: {'cancelled' if done.cancelled else 'failed'}: {done.text}")
            if done.cancelled and goal_handle.is_cancel_requested:
                goal_handle.canceled()
            else:
                goal_handle.abort()
            return result
        g = res.gait
        result.success = True
        result.message = (f"{'cancelled after ' if done.cancelled else ''}{time.monotonic() - t0:.1f} s: "
                          f"{len(g.switch_indices)} switches, solver {g.solver}"
                          + (" (the best gait found before the cancel)" if done.cancelled else ""))
        fill_gait(result, g, body_length)
        result.gait_json = json.dumps(res.to_dict())  # as PlanGait's: execute_gait replays it
        fill_verified(result, res.verified)
        if res.verified is not None:
            result.message += f"; MuJoCo {res.verified_text()}"
        log.info(f"plan_gait_long: {result.message}, predicted ({result.dx_bl:+.3f}, {result.dy_bl:+.3f}) BL, "
                 f"{result.dtheta_rad:+.3f} rad per cycle")
        if done.cancelled and goal_handle.is_cancel_requested:
            goal_handle.canceled()
        else:
            goal_handle.succeed()
        return result

    def destroy_node(self) -> None:
        lp = self._long_plan
        if lp is not None:  # shutting down during a long plan: end its worker now (bounded)
            lp.close(timeout=1.0)
        self.long.destroy()
        self.pool.close()
        super().destroy_node()


def fill_gait(msg, g, body_length: float) -> None:
    """The gait fields PlanGait's response and PlanGaitLong's result share: objective, predicted displacement
    per cycle (BL, rad; m with body_length m), switch indices, solve time (s)."""
    msg.objective = float(g.objective)
    msg.dx_bl, msg.dy_bl, msg.dtheta_rad = g.predicted.dx_bl, g.predicted.dy_bl, g.predicted.dtheta_rad
    msg.dx_m, msg.dy_m = g.predicted.dx_bl * body_length, g.predicted.dy_bl * body_length
    msg.switch_indices = [int(j) for j in g.switch_indices]
    msg.solve_time_s = float(g.solve_time_s)


def fill_verified(resp, verified: dict | None) -> None:
    """PlanGait's expected_* / verify_* fields from physics.verify.verify's answer (NaN and false without)."""
    if verified is None:
        resp.verified = False
        resp.expected_dx_bl = resp.expected_dy_bl = resp.expected_dtheta_rad = math.nan
        resp.verify_max_tilt_deg = resp.verify_prediction_error = math.nan
        resp.verify_confirmed = False
        return
    e = verified["per_cycle"]
    resp.verified = True
    resp.expected_dx_bl, resp.expected_dy_bl, resp.expected_dtheta_rad = e["dx_bl"], e["dy_bl"], e["dtheta_rad"]
    resp.verify_max_tilt_deg = float(verified["max_tilt_deg"])
    resp.verify_prediction_error = float(verified["prediction_error"])
    resp.verify_confirmed = bool(verified["confirmed"])


def rclpy_ok(node: Node) -> bool:
    """False once the node's context is shutting down (a long plan is then cancelled)."""
    return node.context.ok()


def main(args=None) -> None:
    sys.exit(run_node(PlannerNode, args, threads=THREADS))


if __name__ == "__main__":
    main()
