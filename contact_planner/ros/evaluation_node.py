"""evaluation_node: motion-capture poses in, one CycleDisplacement per executed gait cycle out.

Subscribes to
- `pose_topic` (geometry_msgs/PoseStamped, best-effort: matches best-effort vrpn_mocap and reliable
  natnet_ros2 publishers),
- `planned_gait` (contact_planner_interfaces/GaitPlan, transient local): each gait's cycle times and
  per-cycle prediction, by gait_id,
- `joint_states` (sensor_msgs/JointState, best effort): the servos' angles; once heard, a cycle in which
  none came or no joint moved `min_servo_motion_rad` is invalid (a dead or frozen driver),
- `execution_status` (contact_planner_interfaces/ExecutionStatus): a run starts when the driver reports
  STARTED (cycles cut from its start_stamp and the matching plan's cycle_start_s; without a plan the
  trajectory's duration_s split into `cycles_per_trajectory` cycles, predictions NaN) and ends at
  FINISHED, ABORTED or STOPPED;

and publishes every cycle that began on `gait_evaluation` (contact_planner_interfaces/CycleDisplacement),
invalid ones with their reason (gap, NaN, jump, out-of-order stamps, no poses, run ended). Poses stamped
further than `max_clock_offset_s` from the node's clock are rejected with a throttled warning.
All callbacks are short and run on one thread (a SingleThreadedExecutor: the evaluator is not shared).
"""

from __future__ import annotations

import math
import sys
import time
from collections import OrderedDict

from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import JointState

from contact_planner.core.robot import load_robot
from contact_planner.execution.evaluation import (
    DEFAULT_MIN_SERVO_MOTION_RAD,
    CycleReport,
    EvaluationLimits,
    RunEvaluator,
    mean_valid,
    parse_up_axis,
)
from contact_planner_interfaces.msg import CycleDisplacement, ExecutionStatus, GaitPlan
from hexapod_driver import node_params
from hexapod_driver.node_main import run_node
from hexapod_driver.trajectory_msg import duration_from_seconds, seconds_from_duration

PLANS_KEPT = 16
TICK_S = 0.1  # period of the timer that reports cycles whose poses never came (s)
STARVED_TICKS = 3  # a tick later than this many periods follows a stall of this process
POSE_QUEUE = 240  # poses queued while a callback runs (2 s at 120 Hz)
END_STATES = {ExecutionStatus.FINISHED: "finished", ExecutionStatus.ABORTED: "aborted",
              ExecutionStatus.STOPPED: "stopped"}

PARAMETERS = {
    "robot": ("hexapod", "robot name or YAML: body length when a gait has no GaitPlan"),
    "pose_topic": ("/vrpn_mocap/hexapod/pose", "geometry_msgs/PoseStamped of the robot's rigid body"),
    "up_axis": ("z", "world vertical axis of the motion capture: z (ROS) or y (OptiTrack Motive)"),
    "max_gap_s": (0.1, "a cycle with a longer interval without poses is invalid (s)"),
    "max_jump_m": (0.05, "a cycle with a larger position change between consecutive poses is invalid (m)"),
    "max_jump_rad": (0.5, "a cycle with a larger heading change between consecutive poses is invalid (rad)"),
    "max_clock_offset_s": (1.0, "poses stamped further from the node's clock are rejected (s)"),
    "settle_s": (0.5, "a cycle no pose has completed is reported once the poses have stopped arriving for this "
                      "long after its end (a late but live stream is waited for up to max_clock_offset_s) (s)"),
    "max_tilt_deg": (5.0, "a cycle in which the rigid body's up axis tilts more from the vertical is marked "
                          "tipped (deg)"),
    "cycles_per_trajectory": (1, "without a GaitPlan: the trajectory's duration is split into this many cycles"),
    "min_servo_motion_rad": (DEFAULT_MIN_SERVO_MOTION_RAD,
                             "once the driver's joint_states are heard, a cycle in which none came or no joint "
                             "travelled this far is invalid (the servos did not move); 0: no check (rad)"),
}
PARAMS = node_params.from_pairs(PARAMETERS, up_axis={"yaml_true": "y"})


def to_time(t: float) -> Time:
    """builtin_interfaces/Time of t seconds (exact, as the driver converts)."""
    sec, nanosec = duration_from_seconds(t)
    return Time(sec=sec, nanosec=nanosec)


def to_s(stamp) -> float:
    return seconds_from_duration(stamp.sec, stamp.nanosec)


def cycle_message(r: CycleReport) -> CycleDisplacement:
    m = CycleDisplacement(gait_id=r.gait_id, cycle_index=r.index, start_stamp=to_time(r.start),
                          end_stamp=to_time(r.end), dx_bl=r.dx_bl, dy_bl=r.dy_bl, dtheta_rad=r.dtheta_rad,
                          predicted_dx_bl=r.predicted[0], predicted_dy_bl=r.predicted[1],
                          predicted_dtheta_rad=r.predicted[2], valid=r.valid, reason=r.reason,
                          max_tilt_rad=float(r.max_tilt_rad), tipped=bool(r.tipped))
    m.header.frame_id = CycleDisplacement.FRAME_ID  # the body frame at the cycle's start
    m.header.stamp = to_time(r.end)
    return m


def plan_prediction(c: CycleDisplacement) -> tuple[float, float, float]:
    """The prediction a GaitPlan entry carries (its predicted_* fields)."""
    return float(c.predicted_dx_bl), float(c.predicted_dy_bl), float(c.predicted_dtheta_rad)


class PoseArrivals:
    """Count of poses received and the longest wall-clock interval between two arrivals (s): tells a
    motion-capture gap at the source from one in delivery or in this node's executor."""

    def __init__(self) -> None:
        self.n, self.last, self.longest = 0, math.nan, 0.0

    def add(self, t: float) -> None:
        if self.n:
            self.longest = max(self.longest, t - self.last)
        self.n, self.last = self.n + 1, t

    def __str__(self) -> str:
        return f"{self.n} received, longest interval between arrivals {self.longest:.3f} s"


class EvaluationNode(Node):
    def __init__(self):
        super().__init__("evaluation_node")
        values = node_params.declare(self, PARAMS)  # node_params: types kept, integers for floats, read-only
        g = values.__getitem__
        self.limits = EvaluationLimits(max_gap_s=g("max_gap_s"), max_jump_m=g("max_jump_m"),
                                       max_jump_rad=g("max_jump_rad"), max_clock_offset_s=g("max_clock_offset_s"),
                                       settle_s=g("settle_s"), max_tilt_rad=math.radians(g("max_tilt_deg")))
        self.cycles_per_trajectory = int(g("cycles_per_trajectory"))
        if self.cycles_per_trajectory < 1:
            raise ValueError(f"cycles_per_trajectory must be >= 1, got {self.cycles_per_trajectory}")
        self.eval = RunEvaluator(load_robot(g("robot")).body_length, up=parse_up_axis(g("up_axis")), limits=self.limits,
                                 min_servo_motion_rad=float(g("min_servo_motion_rad")))
        self.plans: OrderedDict[str, GaitPlan] = OrderedDict()
        self.run_reports: list[CycleReport] = []
        self._warned: dict[str, tuple[float, int]] = {}
        self._rx = PoseArrivals()
        sensor = QoSProfile(depth=POSE_QUEUE, reliability=ReliabilityPolicy.BEST_EFFORT)
        latched = QoSProfile(depth=PLANS_KEPT, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.create_subscription(PoseStamped, g("pose_topic"), self.on_pose, sensor)
        self.create_subscription(GaitPlan, "planned_gait", self.on_plan, latched)
        self.create_subscription(ExecutionStatus, "execution_status", self.on_status, 50)
        self.create_subscription(JointState, "joint_states", self.on_joints, qos_profile_sensor_data)
        self.pub = self.create_publisher(CycleDisplacement, "gait_evaluation", 50)
        self._last_tick = time.monotonic()
        self.create_timer(TICK_S, self.on_timer)

    def now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def on_plan(self, msg: GaitPlan) -> None:
        self.plans[msg.gait_id] = msg
        self.plans.move_to_end(msg.gait_id)
        while len(self.plans) > PLANS_KEPT:
            self.plans.popitem(last=False)

    def on_status(self, msg: ExecutionStatus) -> None:
        if msg.state == ExecutionStatus.STARTED:
            self.start_run(msg)
        elif msg.state in END_STATES:
            t = to_s(msg.header.stamp) or self.now_s()
            why = END_STATES[msg.state] + (f": {msg.message}" if msg.message else "")
            self.publish(self.eval.stop_run(msg.trajectory_id, None if msg.state == ExecutionStatus.FINISHED
                                            else t, why))

    def start_run(self, msg: ExecutionStatus) -> None:
        start = to_s(msg.start_stamp)
        plan = self.plans.get(msg.trajectory_id)
        try:
            if plan is not None and len(plan.cycle_start_s) >= 2:
                pred = [plan_prediction(c) for c in plan.predicted] if plan.predicted else None
                out = self.eval.start_run(msg.trajectory_id, start, list(plan.cycle_start_s), pred,
                                          body_length=plan.body_length_m or None)
                src = "its GaitPlan"
            else:
                n = self.cycles_per_trajectory
                edges = [msg.duration_s * k / n for k in range(n + 1)]
                out = self.eval.start_run(msg.trajectory_id, start, edges)
                src = f"no GaitPlan for it: its duration in {n} cycle(s), no prediction"
        except ValueError as exc:
            self.get_logger().error(f"cannot evaluate trajectory {msg.trajectory_id}: {exc}")
            return
        self.publish(out)
        run = self.eval.run
        self.run_reports = []
        self._rx = PoseArrivals()
        self.get_logger().info(f"run {msg.trajectory_id} started at {start:.3f}: {len(run.edges) - 1} cycles "
                               f"({src})")

    def on_joints(self, msg: JointState) -> None:
        """The servos' reported angles (the driver's clock): what says whether a cycle moved them."""
        t = to_s(msg.header.stamp) or self.now_s()
        self.eval.add_joints(t, list(msg.position))

    def on_pose(self, msg: PoseStamped) -> None:
        self._rx.add(time.monotonic())
        p, o = msg.pose.position, msg.pose.orientation
        out, why = self.eval.add_pose(to_s(msg.header.stamp), (p.x, p.y, p.z), (o.x, o.y, o.z, o.w),
                                      now=self.now_s())
        if why:
            self.warn_throttled(why)
        self.publish(out)

    def warn_throttled(self, why: str, period_s: float = 5.0) -> None:
        """At most one warning per kind of rejection every period_s, with the count since the last one."""
        kind = why.split(":", 1)[0]
        now = time.monotonic()
        last, count = self._warned.get(kind, (-math.inf, 0))
        if now - last >= period_s:
            more = f" ({count} more since the last warning)" if count else ""
            self.get_logger().warn(f"pose ignored: {why.split(': ', 1)[-1]}{more}")
            self._warned[kind] = (now, 0)
        else:
            self._warned[kind] = (last, count + 1)

    def on_timer(self) -> None:
        """Report cycles given up on (RunEvaluator.tick); not right after this node was starved: the poses
        queued meanwhile are taken first (the executor would run this timer before them)."""
        t = time.monotonic()
        late, self._last_tick = t - self._last_tick, t
        if late > STARVED_TICKS * TICK_S:
            return
        self.publish(self.eval.tick(self.now_s()))

    def publish(self, reports: list[CycleReport]) -> None:
        for r in reports:
            self.pub.publish(cycle_message(r))
            self.run_reports.append(r)
            p = r.predicted
            text = (f"cycle {r.index} of {r.gait_id}: dx {r.dx_bl:+.3f} BL, dy {r.dy_bl:+.3f} BL, "
                    f"dtheta {r.dtheta_rad:+.3f} rad (predicted {p[0]:+.3f}, {p[1]:+.3f}, {p[2]:+.3f})")
            if r.valid:
                self.get_logger().info(text)
            else:
                self.get_logger().warn(f"{text} INVALID: {r.reason}")
        if reports and self.eval.run is None:
            m = mean_valid(self.run_reports)
            self.get_logger().info(f"run {reports[-1].gait_id} done: mean over {m['cycles']} valid of "
                                   f"{len(self.run_reports)} cycles: dx {m['dx_bl']:+.3f} BL, "
                                   f"dy {m['dy_bl']:+.3f} BL, dtheta {m['dtheta_rad']:+.3f} rad; "
                                   f"poses since its start: {self._rx}")
            self.run_reports = []


def main(args=None) -> None:
    sys.exit(run_node(EvaluationNode, args, threads=1))


if __name__ == "__main__":
    main()
