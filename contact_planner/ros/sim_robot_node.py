"""sim_robot_node: a simulated robot, seen by a simulated motion capture.

`engine` chooses the robot's world: `mujoco` (default: the rigid-body world generated from the robot
YAML, contact_planner.physics; the pose carries the body's tilt), `mujoco-ideal` (the same world held
to the planner's assumptions: level body, equal prescribed loads) or `quasistatic` (the planner's own
full model, contact_planner.execution.sim_robot.SimRobot).
With `bus_link` set (a path) and a MuJoCo engine, the node also is the robot's servo chain: an emulated
AX-12A bus on a pty, linked at that path, whose servos are the world's actuators
(contact_planner.physics.bus_world.WorldBus, in a child process of its own so that the node never delays
a reply: the driver's goal writes drive them, their joint angles are what it reads back), so servo lag,
torque limits and the bus are one model; the world then steps with
the wall clock and `joint_states` is not needed. Otherwise it
subscribes to `joint_states` (sensor_msgs/JointState: the driver's present positions, so servo lag and
feedback sampling are part of the run). Samples are queued on arrival and stepped in batches
(`advance`, 10 Hz, from the frame timer: the node runs on one thread),
so a slow step never loses samples; the track carries the samples' stamps (header stamp, else
arrival). Publishes
- the rigid body's pose as a motion-capture driver would (geometry_msgs/PoseStamped, best-effort sensor
  QoS, `frame_id`, default `/vrpn_mocap/<rigid_body>/pose`): frames on a fixed 1/rate_hz grid, each
  stamped with its capture time and the pose the track has at that time, sent once the joint samples
  covering it are processed (about one joint_states period later) and `latency_s` has passed (sent
  in bursts at 30 Hz: a 120 Hz timer costs the executor twice the CPU), with
  noise and seeded dropouts (contact_planner.execution.sim_robot.MocapModel); without joint states for 0.5 s the
  robot holds and frames run up to the present;
- `~/markers` (visualization_msgs/MarkerArray, same frame and up axis): the segments, the feet (green in
  stance, grey in swing) and the track of the geometric centre.
"""

from __future__ import annotations

import math
import os
import sys
import threading
import time
from typing import TYPE_CHECKING

from geometry_msgs.msg import Point, PoseStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from contact_planner.core.robot import load_robot
from contact_planner.execution.evaluation import parse_up_axis
from contact_planner.execution.sim_robot import MocapModel, SimRobot, TrackBuffer, plane_to_world
from hexapod_driver import node_params
from hexapod_driver.node_main import run_node
from hexapod_driver.trajectory_msg import duration_from_seconds, seconds_from_duration

if TYPE_CHECKING:
    from contact_planner.physics.bus_world import WorldBusProcess
    from contact_planner.physics.sim import MujocoSimRobot

ENGINES = ("mujoco", "mujoco-ideal", "quasistatic")
PARAMETERS = {
    "robot": ("hexapod", "robot name or YAML path"),
    "engine": ("mujoco", "the simulated world: mujoco (rigid body), mujoco-ideal (level body, equal loads) or "
                         "quasistatic (the planner's full model)"),
    "bus_link": ("", "MuJoCo engines: also serve the robot's AX-12A bus on a pty linked at this path, its servos "
                     "the world's actuators (empty: follow joint_states)"),
    "feedback_period_s": (0.1, "MuJoCo engines on joint_states: the driver's feedback period per servo (s)"),
    "rigid_body": ("hexapod", "motion-capture rigid body name (pose topic /vrpn_mocap/<rigid_body>/pose)"),
    "pose_topic": ("", "pose topic; empty: /vrpn_mocap/<rigid_body>/pose"),
    "frame_id": ("world", "frame of the pose and the markers"),
    "up_axis": ("z", "world vertical axis: z (ROS, vrpn_mocap) or y (OptiTrack Motive)"),
    "rate_hz": (120.0, "motion-capture frame rate (Hz)"),
    "height_m": (0.05, "height of the rigid body above the ground (m)"),
    "noise_m": (0.0, "standard deviation of the position noise per frame (m)"),
    "noise_rad": (0.0, "standard deviation of the heading noise per frame (rad)"),
    "latency_s": (0.0, "delay between capture (the stamp) and publication (s)"),
    "dropout_rate_hz": (0.0, "expected motion-capture dropouts per second"),
    "dropout_s": (0.2, "length of each dropout (s)"),
    "seed": (0, "seed of the noise and dropouts"),
    "stance_tolerance_deg": (2.0, "quasistatic engine: a leg is in stance within this angle of its stance angle (deg)"),
    "substeps": (4, "quasistatic engine: integration steps between two joint samples"),
    "marker_rate_hz": (10.0, "rate of the MarkerArray (Hz); 0: none"),
    "track_points": (2000, "points of the track kept for the markers"),
}
PARAMS = node_params.from_pairs(PARAMETERS, up_axis={"yaml_true": "y"})

STEP_RATE_HZ = 10.0  # how often queued joint samples are stepped (one batch each: 8 samples cost 3x one)
PUBLISH_RATE_HZ = 30.0  # how often due frames are sent (frames keep their 1/rate_hz grid of stamps)
IDLE_S = 0.5  # without joint states for this long the robot holds and frames run up to now
POSE_QOS = QoSProfile(depth=240, reliability=ReliabilityPolicy.BEST_EFFORT)  # best effort as a mocap driver;
# deep enough for the burst sent after a stall (2 s at 120 Hz)
STALL_WARN_S = 0.25  # a frame timer later than this is logged (the process was starved)
MAX_BACKLOG_S = 10.0  # frames further behind than this are dropped (a starved process catches up)

GREEN = ColorRGBA(r=0.1, g=0.8, b=0.2, a=1.0)
GREY = ColorRGBA(r=0.6, g=0.6, b=0.6, a=1.0)


class SimRobotNode(Node):
    def __init__(self):
        super().__init__("sim_robot_node")
        values = node_params.declare(self, PARAMS)  # node_params: types kept, integers for floats, read-only
        g = values.__getitem__
        robot = load_robot(g("robot"))
        rate = float(g("rate_hz"))
        if not (rate > 0 and math.isfinite(rate)):
            raise ValueError(f"rate_hz must be positive, got {rate}")
        engine = str(g("engine"))
        if engine not in ENGINES:
            raise ValueError(f"engine must be one of {', '.join(ENGINES)}, got {engine[:40]!r}")
        self.sim: SimRobot | MujocoSimRobot | WorldBusProcess  # the robot drawn by the markers
        self.stepper: SimRobot | MujocoSimRobot | None = None  # stepped on joint_states
        self.bus: WorldBusProcess | None = None
        if engine == "quasistatic":
            if g("bus_link"):
                raise ValueError("bus_link needs a MuJoCo engine (the quasi-static model has no servos)")
            self.sim = self.stepper = SimRobot(robot, math.radians(g("stance_tolerance_deg")), int(g("substeps")))
        elif g("bus_link"):
            from contact_planner.physics.bus_world import WorldBusProcess  # deferred: mujoco

            self.sim = self.bus = WorldBusProcess(robot, link=str(g("bus_link")), ideal=engine == "mujoco-ideal")
        else:
            from contact_planner.physics.sim import MujocoSimRobot  # deferred: mujoco

            self.sim = self.stepper = MujocoSimRobot(robot, ideal=engine == "mujoco-ideal",
                                                     feedback_period_s=float(g("feedback_period_s")))
        self.mocap = MocapModel(up=parse_up_axis(g("up_axis")), height_m=g("height_m"), noise_m=g("noise_m"),
                                noise_rad=g("noise_rad"), latency_s=g("latency_s"),
                                dropout_rate_hz=g("dropout_rate_hz"), dropout_s=g("dropout_s"), seed=int(g("seed")))
        self.frame, self.up, self.height = g("frame_id"), parse_up_axis(g("up_axis")), float(g("height_m"))
        self.rate = rate
        self.buffer = TrackBuffer(tuple(self.sim.pose) + ((0.0, 0.0) if engine != "quasistatic" else ()))
        self.track: list[tuple[float, float]] = []  # for the markers
        self.track_points = max(2, int(g("track_points")))
        self.lock = threading.Lock()  # guards pending, buffer, last_rx (one thread now; kept for safety)
        self.pending: list[tuple[float, list[str], list[float]]] = []
        self.last_stamp = -math.inf
        self.last_rx = -math.inf
        self._last_frame_call = time.monotonic()
        self.next_frame = self.now_s()
        self._warned_unknown: set[str] = set()
        topic = g("pose_topic") or f"/vrpn_mocap/{g('rigid_body')}/pose"
        self.pub_pose = self.create_publisher(PoseStamped, topic, POSE_QOS)
        self.pub_markers = self.create_publisher(MarkerArray, "~/markers", 5)
        # one thread (SingleThreadedExecutor): joint samples are queued on arrival, the frame timer steps
        # them (every 1/STEP_RATE_HZ) and then captures and sends frames
        if self.bus is None:  # serving the bus, the world reads its own joints: joint states would only pile up
            self.create_subscription(JointState, "joint_states", self.on_joints,
                                     QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
        self._last_step = -math.inf
        self._lost_checked, self._lost_reported = time.monotonic(), 0.0
        self.create_timer(1.0 / min(rate, PUBLISH_RATE_HZ), self.on_frame)
        if g("marker_rate_hz") > 0:
            self.create_timer(1.0 / g("marker_rate_hz"), self.on_markers)
        self.get_logger().info(f"simulated {robot.name} ({engine}) on {topic} at {rate:g} Hz, {self.up}-up, "
                               f"frame {self.frame}")

    def now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def on_joints(self, msg: JointState) -> None:
        """Queue the sample (cheap: stepping happens in on_step); stamp = header stamp, else arrival."""
        t = seconds_from_duration(msg.header.stamp.sec, msg.header.stamp.nanosec)
        now = self.now_s()
        if not (t > 0 and abs(t - now) < 5.0):
            t = now
        with self.lock:
            t = max(t, self.last_stamp)
            self.last_stamp = t
            self.pending.append((t, list(msg.name), list(msg.position)))
            self.last_rx = time.monotonic()

    def on_step(self) -> None:
        """Step the model through the queued samples in one batch; the track gets their stamps.
        (With the bus served here the world steps on its own: take the track it recorded.)"""
        if self.bus is not None:
            rows = self.bus.take_track()
            if time.monotonic() - self._lost_checked > 5.0:
                self._lost_checked = time.monotonic()
                lost = self.bus.lost_s
                if lost > self._lost_reported + 0.05:
                    self.get_logger().warn(f"the physics world lost {lost:.2f} s of simulated time in all: its "
                                           "process was starved (the robot stood still meanwhile)")
                    self._lost_reported = lost
            with self.lock:
                self.buffer.extend(rows)
                self.last_rx = time.monotonic()
            if len(rows):
                self.track += [(float(x), float(y)) for x, y in rows[:: self.bus.substeps, 1:3]]
                del self.track[:-self.track_points]
            return
        with self.lock:
            batch, self.pending = self.pending, []
        if not batch:
            return
        unknown: list[str] = []
        try:
            assert self.stepper is not None  # set whenever the bus is not served here
            rows = self.stepper.advance(batch, unknown)
        except ValueError as exc:
            self.get_logger().warn(f"joint states ignored: {exc}", throttle_duration_sec=5.0)
            return
        with self.lock:
            self.buffer.extend(rows)
        if len(rows):
            self.track += [(float(x), float(y)) for x, y in rows[:: self.sim.substeps, 1:3]]
            del self.track[:-self.track_points]
        new = set(unknown) - self._warned_unknown
        if new:
            self._warned_unknown |= new
            self.get_logger().warn(f"joints not in the robot model ignored: {sorted(new)}")

    def on_frame(self) -> None:
        """Capture frames on a fixed 1/rate grid up to the time the processed joint samples cover
        (up to now when no joint states came for IDLE_S: the robot holds), then publish the due ones."""
        if time.monotonic() - self._last_step >= 1.0 / STEP_RATE_HZ:
            self._last_step = time.monotonic()
            self.on_step()
        now = self.now_s()
        late = time.monotonic() - self._last_frame_call
        self._last_frame_call += late
        if late > STALL_WARN_S:
            self.get_logger().warn(f"frame timer ran {late:.3f} s after its previous run (period "
                                   f"{1 / PUBLISH_RATE_HZ:.3f} s): this process was starved", throttle_duration_sec=5.0)
        with self.lock:
            idle = not self.pending and time.monotonic() - self.last_rx > IDLE_S
            limit = now if idle else min(now, self.buffer.latest)
            if limit - self.next_frame > MAX_BACKLOG_S:  # a long stall: those frames are lost (a dropout)
                self.next_frame += math.ceil((limit - self.next_frame - MAX_BACKLOG_S) * self.rate) / self.rate
            while self.next_frame <= limit:
                self.mocap.capture(self.next_frame, self.buffer.pose_at(self.next_frame))
                self.next_frame += 1.0 / self.rate
        for stamp, pos, quat in self.mocap.due(now):
            msg = PoseStamped()
            msg.header.frame_id = self.frame
            msg.header.stamp.sec, msg.header.stamp.nanosec = duration_from_seconds(stamp)
            p, o = msg.pose.position, msg.pose.orientation
            p.x, p.y, p.z = (float(v) for v in pos)
            o.x, o.y, o.z, o.w = (float(v) for v in quat)
            self.pub_pose.publish(msg)

    def _marker(self, ns: str, kind: int, pts, scale: float, color: ColorRGBA, stamp) -> Marker:
        m = Marker(ns=ns, id=0, type=kind, action=Marker.ADD, color=color)
        m.header.frame_id, m.header.stamp = self.frame, stamp
        m.pose.orientation.w = 1.0
        m.scale.x = m.scale.y = m.scale.z = scale
        m.points = [Point(x=float(a), y=float(b), z=float(c)) for a, b, c in pts]
        return m

    def on_markers(self) -> None:
        segs, feet, stance = self.sim.segments(), self.sim.feet(), self.sim.stance.copy()  # same thread as on_step
        track = list(self.track)
        stamp = self.get_clock().now().to_msg()
        up, h = self.up, self.height
        seg = self._marker("segments", Marker.LINE_LIST, plane_to_world(segs.reshape(-1, 2), up, h), 0.01,
                           ColorRGBA(r=0.2, g=0.4, b=0.9, a=1.0), stamp)
        foot = self._marker("feet", Marker.SPHERE_LIST, plane_to_world(feet, up, 0.0), 0.02, GREY, stamp)
        foot.colors = [GREEN if s else GREY for s in stance]
        arr = [seg, foot]
        if len(track) >= 2:
            arr.append(self._marker("track", Marker.LINE_STRIP, plane_to_world(track, up, 0.0), 0.004,
                                    ColorRGBA(r=0.9, g=0.5, b=0.1, a=1.0), stamp))
        self.pub_markers.publish(MarkerArray(markers=arr))


    def destroy_node(self):
        if self.bus is not None:
            self.bus.stop(quiet_s=1.0, linger_s=10.0)  # the driver may still be turning the torque off
            link = self.bus.link
            if link and os.path.islink(link) and os.readlink(link) == self.bus.device:
                os.unlink(link)
        return super().destroy_node()


def main(args=None) -> None:
    sys.exit(run_node(SimRobotNode, args, threads=1))


if __name__ == "__main__":
    main()
