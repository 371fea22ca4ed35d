"""planner_node: the /plan_gait service; publishes the planned joint trajectory for the driver.

A thin ROS adapter: request -> `PlanRequest` -> `Planner.plan` -> `execution.build_execution`.
With `publish`, the GaitPlan goes out on `planned_gait` (transient local) and
the trajectory on `joint_trajectory` (both stamped with the gait id), and the
response leaves the trajectory and gait JSON out unless `full_response`.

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

import sys
import time
import traceback

from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from trajectory_msgs.msg import JointTrajectory

from contact_planner_interfaces.msg import GaitPlan
from contact_planner_interfaces.srv import PlanGait
from hexapod_driver.config import DriverConfig, DriverConfigError, load_driver_config
from hexapod_driver.motion import TrajectoryError, validate_trajectory
from hexapod_driver.trajectory_msg import from_msg

from . import node_params as np_
from .execution import build_execution
from .executor_node import gait_plan_msg, gait_plan_qos, stamp_id, trajectory_msg
from .node_main import run_node
from .node_params import Param
from .planner_pool import AtlasBuilding, PlannerPool, load_robot_set
from .request import MAX_DT, MIN_DT, PlanningError, PlanRequest, quote
from .robot import MAX_GRID, RobotConfigError

SUBSCRIBER_WAIT_S = 2.0  # with publish: wait this long for a trajectory subscriber to match

PARAMS = {
    "robots": Param(["hexapod", "centipede"], np_.STRINGS,
                    "robots served: package robot names, robot YAML paths or directories of YAMLs; a request "
                    "may name only these", live=False),
    "robot": Param("hexapod", np_.STRING, "the robot of requests that name none (one of robots)"),
    "preload": Param(True, np_.BOOL, "build or load every robot's atlas at start-up, in the background",
                     live=False),
    "grid": Param(0, np_.INT, "atlas grid points per axis (0: each robot's default, else at least 5); "
                  "a change builds the atlases anew", 0, MAX_GRID),
    "trajectory_dt": Param(0.02, np_.FLOAT, "trajectory set-point spacing (s)", MIN_DT, MAX_DT),
    "report_true_model": Param(False, np_.BOOL, "also simulate each fast-model plan's cycle on the full "
                               "quasi-static model (in gait_json; about 0.15 s per plan on the hexapod)"),
    "planner_cache": Param(4, np_.INT, "ready planners kept (robot x grid; least recently used dropped)", 1, 32,
                           live=False),
}


class PlannerNode(Node):
    def __init__(self):
        super().__init__("planner_node")
        self.p = np_.declare(self, PARAMS)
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
        if self.p["preload"]:
            order = self.pool.preload(self.pool.names(), self.p["grid"], first=self.p["robot"])
            log.info(f"atlases queued: {', '.join(order)} (the default robot first, then cached ones)")
        log.info(f"serving {srv.srv_name} for {', '.join(self.pool.names()) or 'no robots'}"
                 + (" (atlases loading in the background)" if self.p["preload"] else ""))

    # ------------------------------------------------------------ parameters
    def on_set_parameters(self, params) -> SetParametersResult:
        for prm in params:
            spec = PARAMS.get(prm.name)
            if spec is None:
                continue
            if not spec.live:
                return SetParametersResult(successful=False, reason=f"{prm.name} is read-only on a running node")
            v, why = np_.check(prm.name, spec, prm.value)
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
                self.p[prm.name] = np_.check(prm.name, PARAMS[prm.name], prm.value)[0]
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
            request = PlanRequest.from_fields(req, {"trajectory_dt": self.p["trajectory_dt"],
                                                    "report_true_model": self.p["report_true_model"]})
            name = request.robot or self.p["robot"]
            p = self.pool.get(name, self.p["grid"])
            res = p.plan(request)
            ex = build_execution(p.robot, res)
            stamp = self.get_clock().now().to_msg()
            traj = trajectory_msg(ex.trajectory, stamp)
            note = self.check_with_driver(name, traj)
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
        resp.objective = float(g.objective)
        resp.dx_bl, resp.dy_bl, resp.dtheta_rad = g.predicted.dx_bl, g.predicted.dy_bl, g.predicted.dtheta_rad
        resp.switch_indices = [int(j) for j in g.switch_indices]
        resp.solve_time_s = float(g.solve_time_s)
        resp.gait_id = stamp_id(stamp)
        if req.publish:  # the plan first (transient local), so the evaluation knows the cycles it starts
            self.pub_plan.publish(gait_plan_msg(ex, stamp))
            # a volatile topic: a driver discovered but not yet matched would miss it (just after start-up)
            deadline = time.monotonic() + SUBSCRIBER_WAIT_S
            while self.pub.get_subscription_count() == 0 and time.monotonic() < deadline:
                time.sleep(0.02)
            self.pub.publish(traj)
            if self.pub.get_subscription_count() == 0:
                resp.message += f"; nobody subscribes to {self.pub.topic_name}: the trajectory went nowhere"
        if not req.publish or req.full_response:
            resp.gait_json = ex.gait_json()
            resp.trajectory = traj
        log.info(f"planned {g.robot} {g.direction}: {resp.message}, predicted "
                 f"({resp.dx_bl:+.3f}, {resp.dy_bl:+.3f}) BL, {resp.dtheta_rad:+.3f} rad per cycle")
        return resp

    def destroy_node(self) -> None:
        self.pool.close()
        super().destroy_node()


def main(args=None) -> None:
    sys.exit(run_node(PlannerNode, args))


if __name__ == "__main__":
    main()
