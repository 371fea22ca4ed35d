"""planner_node: the /plan_gait service; publishes the planned joint trajectory for the driver.

A thin ROS adapter: request -> `PlanRequest` -> `Planner.plan` -> `execution.build_execution`.
With `publish`, the GaitPlan goes out on `planned_gait` (transient local) and
the trajectory on `joint_trajectory` (both stamped with the gait id), and the
response leaves the trajectory and gait JSON out unless `full_response`.
Parameters: robot (hexapod), grid (0: the robot's default), trajectory_dt (0.02 s).
The atlas of each robot is built (or loaded from the cache) once, on first use.
"""

from __future__ import annotations

import sys
import traceback

from rclpy.node import Node
from trajectory_msgs.msg import JointTrajectory

from contact_planner_interfaces.msg import GaitPlan
from contact_planner_interfaces.srv import PlanGait

from .execution import build_execution
from .executor_node import gait_plan_msg, gait_plan_qos, stamp_id, trajectory_msg
from .node_main import run_node
from .planner import Planner
from .request import PlanningError, PlanRequest
from .robot import RobotConfigError


class PlannerNode(Node):
    def __init__(self):
        super().__init__("planner_node")
        self.declare_parameter("robot", "hexapod")
        self.declare_parameter("grid", 0)
        self.declare_parameter("trajectory_dt", 0.02)
        self.planners: dict[str, Planner] = {}
        self.pub = self.create_publisher(JointTrajectory, "joint_trajectory", 10)
        self.pub_plan = self.create_publisher(GaitPlan, "planned_gait", gait_plan_qos())
        self.create_service(PlanGait, "plan_gait", self.on_plan)
        self.get_logger().info("serving /plan_gait")

    def planner(self, name: str) -> Planner:
        name = name or self.get_parameter("robot").value
        if name not in self.planners:
            grid = int(self.get_parameter("grid").value) or None
            self.planners[name] = Planner(name, grid=grid)
        return self.planners[name]

    def on_plan(self, req: PlanGait.Request, resp: PlanGait.Response) -> PlanGait.Response:
        try:
            request = PlanRequest.from_fields(
                req, {"trajectory_dt": float(self.get_parameter("trajectory_dt").value)})
            p = self.planner(request.robot)
            res = p.plan(request)
            ex = build_execution(p.robot, res)
        except (RobotConfigError, PlanningError) as exc:
            resp.success, resp.message = False, str(exc)
            self.get_logger().warn(f"plan_gait refused: {exc}")
            return resp
        except Exception:  # a bug, not a bad request: answer and keep serving
            resp.success, resp.message = False, "internal error"
            self.get_logger().error(f"plan_gait internal error:\n{traceback.format_exc()}")
            return resp
        g = res.gait
        resp.success, resp.message = True, f"{len(g.switch_indices)} switches, solver {g.solver}"
        resp.objective = float(g.objective)
        resp.dx_bl, resp.dy_bl, resp.dtheta_rad = g.predicted.dx_bl, g.predicted.dy_bl, g.predicted.dtheta_rad
        resp.switch_indices = [int(j) for j in g.switch_indices]
        resp.solve_time_s = float(g.solve_time_s)
        stamp = self.get_clock().now().to_msg()
        resp.gait_id = stamp_id(stamp)
        traj = trajectory_msg(ex.trajectory, stamp)
        if req.publish:  # the plan first (transient local), so the evaluation knows the cycles it starts
            self.pub_plan.publish(gait_plan_msg(ex, stamp))
            self.pub.publish(traj)
        if not req.publish or req.full_response:
            resp.gait_json = ex.gait_json()
            resp.trajectory = traj
        self.get_logger().info(f"planned {g.robot} {g.direction}: {resp.message}, predicted "
                               f"({resp.dx_bl:+.3f}, {resp.dy_bl:+.3f}) BL, {resp.dtheta_rad:+.3f} rad per cycle")
        return resp


def main(args=None) -> None:
    sys.exit(run_node(PlannerNode, args))


if __name__ == "__main__":
    main()
