"""planner_node: the /plan_gait service; publishes the planned joint trajectory for the driver.

A thin ROS adapter over `planner.Planner` and `trajectory.gait_trajectory`.
Parameters: robot (hexapod), grid (0: the robot's default), trajectory_dt (0.02 s).
The atlas of each robot is built (or loaded from the cache) once, on first use.
"""

from __future__ import annotations

import json
import math

import numpy as np
import rclpy
from builtin_interfaces.msg import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from contact_planner_interfaces.srv import PlanGait

from .planner import Planner
from .robot import RobotConfigError
from .trajectory import JointTrajectoryArray, gait_trajectory


def to_msg(tr: JointTrajectoryArray) -> JointTrajectory:
    msg = JointTrajectory()
    msg.joint_names = list(tr.joint_names)
    for t, q in zip(tr.times, tr.positions, strict=True):
        pt = JointTrajectoryPoint()
        pt.positions = [float(v) for v in q]
        sec = int(math.floor(t))
        pt.time_from_start = Duration(sec=sec, nanosec=int(round((t - sec) * 1e9)) % 1_000_000_000)
        msg.points.append(pt)
    return msg


class PlannerNode(Node):
    def __init__(self):
        super().__init__("planner_node")
        self.declare_parameter("robot", "hexapod")
        self.declare_parameter("grid", 0)
        self.declare_parameter("trajectory_dt", 0.02)
        self.planners: dict[str, Planner] = {}
        self.pub = self.create_publisher(JointTrajectory, "joint_trajectory", 10)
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
            p = self.planner(req.robot)
            res = p.plan(
                req.direction or "forward", int(req.contact_switches),
                req.switch_penalty if req.switch_penalty > 0 else None, req.field_model or "potential",
                req.samples or None, bool(req.pair), req.contact_noise or None,
                req.max_rotation if req.max_rotation > 0 else None,
            )
            gaits = [res.gait] + ([res.partner] if res.partner is not None else [])
            cycles = max(1, int(req.cycles))
            parts = [gait_trajectory(p.robot, g, req.cycle_period_s or 4.0, req.switch_duration_s or 0.4,
                                     float(self.get_parameter("trajectory_dt").value), cycles) for g in gaits]
            tr = parts[0]
            if len(parts) > 1:  # the partner follows the gait: shift its times after the first part
                b = parts[1]
                tr = JointTrajectoryArray(tr.joint_names, np.concatenate([tr.times, b.times[1:] + tr.times[-1]]),
                                          np.vstack([tr.positions, b.positions[1:]]),
                                          np.vstack([tr.legs_down, b.legs_down[1:]]), tr.leg_names,
                                          tr.cycle_time_s)
        except (RobotConfigError, ValueError) as exc:
            resp.success, resp.message = False, str(exc)
            self.get_logger().warn(f"plan_gait refused: {exc}")
            return resp
        g = res.gait
        resp.success, resp.message = True, f"{len(g.switch_indices)} switches, solver {g.solver}"
        resp.objective = float(g.objective)
        resp.dx_bl, resp.dy_bl, resp.dtheta_rad = (float(g.predicted[k]) for k in ("dx_bl", "dy_bl", "dtheta_rad"))
        resp.switch_indices = [int(j) for j in g.switch_indices]
        resp.gait_json = json.dumps(res.to_dict())
        resp.solve_time_s = float(g.solve_time_s)
        resp.trajectory = to_msg(tr)
        if req.publish:
            self.pub.publish(resp.trajectory)
        self.get_logger().info(f"planned {g.robot} {g.direction}: {resp.message}, predicted "
                               f"({resp.dx_bl:+.3f}, {resp.dy_bl:+.3f}) BL, {resp.dtheta_rad:+.3f} rad per cycle")
        return resp


def main(args=None) -> None:
    rclpy.init(args=args)
    node = None
    try:
        node = PlannerNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
