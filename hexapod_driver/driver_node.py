"""driver_node: joint_trajectory in, AX-12A goal positions out, joint_states and diagnostics back.

A thin ROS adapter over `driver.DriverCore`. One bus thread owns the port: it
sends goals by sync write at `control_rate` Hz and reads one servo per
feedback slot (every servo `feedback_rate` times a second), sleeping between
slots. The ROS thread only validates incoming trajectories and hands them over.

Parameters: port (/dev/ttyUSB0), baudrate (1000000), robot (hexapod or a robot
YAML path with a `joints` servo map), control_rate (50.0 Hz), feedback_rate
(10.0 Hz per servo), safe_policy (hold | torque_off, on a fault),
shutdown_policy (torque_off | hold), mock (false: use the in-memory bus),
return_delay_us (0.0; negative leaves the servos' setting), write_angle_limits
(false), latency_timer_ms (negative: read from sysfs, else the SDK's 16).
"""

from __future__ import annotations

import math
import threading
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from contact_planner.robot import load_robot

from . import ax12
from .bus import BusError, DynamixelBus, MockBus
from .driver import DriverCore, TrajectoryError, bus_budget, usb_latency_timer_ms, validate_trajectory


class DriverNode(Node):
    def __init__(self):
        super().__init__("driver_node")
        p = {
            "port": "/dev/ttyUSB0", "baudrate": 1_000_000, "robot": "hexapod", "control_rate": 50.0,
            "feedback_rate": 10.0, "safe_policy": "hold", "shutdown_policy": "torque_off", "mock": False,
            "return_delay_us": 0.0, "write_angle_limits": False, "latency_timer_ms": -1.0,
        }
        for k, v in p.items():
            self.declare_parameter(k, v)
        g = lambda k: self.get_parameter(k).value  # noqa: E731
        robot = load_robot(g("robot"))
        self.calibrations = ax12.calibrations_from_robot(robot)
        self.cal = {c.name: c for c in self.calibrations}
        self.control_rate = float(g("control_rate"))
        self.feedback_rate = float(g("feedback_rate"))
        if not (self.control_rate > 0 and self.feedback_rate > 0):
            raise ValueError("control_rate and feedback_rate must be positive")
        self.shutdown_policy = g("shutdown_policy")
        if self.shutdown_policy not in ("torque_off", "hold"):
            raise ValueError(f"shutdown_policy must be torque_off or hold, got {self.shutdown_policy!r}")
        latency = g("latency_timer_ms")
        sysfs_latency = usb_latency_timer_ms(g("port"))
        if latency < 0:
            latency = sysfs_latency
        if g("mock"):
            self.bus = MockBus([c.servo_id for c in self.calibrations])
        else:
            self.bus = DynamixelBus(g("port"), int(g("baudrate")), latency_timer_ms=latency)
        self.bus.open()
        rd = g("return_delay_us")
        self.core = DriverCore(self.bus, self.calibrations, g("safe_policy"),
                               return_delay_us=None if rd < 0 else rd, write_angle_limits=g("write_angle_limits"),
                               log=lambda m: self.get_logger().warn(m))
        for w in self.core.startup():
            self.get_logger().warn(w)
        read_ms = self.core.measure_read_ms()
        self.budget = bus_budget(len(self.calibrations), self.control_rate, self.feedback_rate, int(g("baudrate")),
                                 read_ms, sysfs_latency, max(rd, 0.0))
        b = self.budget
        self.get_logger().info(
            f"bus budget: sync write {b.sync_bytes} B x {b.control_rate_hz:g} Hz, {b.servos} reads of {b.read_bytes} B "
            f"x {b.feedback_rate_hz:g} Hz; {b.bytes_per_s:.0f} B/s = {b.wire_fraction:.1%} of the wire, "
            f"measured read {b.read_time_ms:.2f} ms, bus busy {b.busy_fraction:.0%}")
        for w in b.warnings:
            self.get_logger().warn(w)

        self.pub_state = self.create_publisher(JointState, "joint_states", 10)
        self.pub_diag = self.create_publisher(DiagnosticArray, "diagnostics", 10)
        self.create_subscription(JointTrajectory, "joint_trajectory", self.on_trajectory, 10)
        self._pending = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._thread = threading.Thread(target=self._bus_loop, name="dynamixel-bus", daemon=True)
        self._thread.start()
        self.create_timer(1.0, self.publish_diagnostics)

    # ROS thread: validate and hand over
    def on_trajectory(self, msg: JointTrajectory) -> None:
        try:
            times = [pt.time_from_start.sec + pt.time_from_start.nanosec * 1e-9 for pt in msg.points]
            positions = [list(pt.positions) for pt in msg.points]
            if any(len(p) != len(msg.joint_names) for p in positions):
                raise TrajectoryError("a point's positions do not match joint_names")
            traj = validate_trajectory(list(msg.joint_names), times, positions, self.cal)
        except TrajectoryError as exc:
            self.get_logger().error(f"trajectory rejected, holding: {exc}")
            return
        with self._lock:
            self._pending = traj
        self._wake.set()

    # bus thread: the only user of the port
    def _bus_loop(self) -> None:
        ctrl_dt = 1.0 / self.control_rate
        fb_dt = 1.0 / (self.feedback_rate * max(len(self.calibrations), 1))
        now = time.monotonic()
        next_ctrl, next_fb, next_state = now, now, now
        while not self._stop.is_set():
            now = time.monotonic()
            with self._lock:
                traj, self._pending = self._pending, None
            try:
                if traj is not None:
                    try:
                        self.core.accept(traj, now)
                        self.get_logger().info(f"trajectory accepted: {len(traj.times)} points, "
                                               f"{traj.times[-1]:.2f} s")
                    except TrajectoryError as exc:
                        self.get_logger().error(f"trajectory rejected: {exc}")
                if now >= next_ctrl:
                    self.core.control_step(now)
                    next_ctrl = max(next_ctrl + ctrl_dt, now)
                if now >= next_fb:
                    self.core.feedback_step(now)
                    next_fb = max(next_fb + fb_dt, now)
                if now >= next_state:
                    self.publish_state()
                    next_state = max(next_state + 1.0 / self.feedback_rate, now)
            except (BusError, ValueError) as exc:  # never let the bus thread die
                self.get_logger().error(f"bus loop: {exc}")
            wait = min(next_ctrl, next_fb, next_state) - time.monotonic()
            if wait > 0:
                self._wake.wait(wait)
                self._wake.clear()

    def publish_state(self) -> None:
        names, pos, vel, eff = self.core.joint_state()
        msg = JointState()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.name, msg.position, msg.velocity, msg.effort = names, pos, vel, eff
        self.pub_state.publish(msg)

    def publish_diagnostics(self) -> None:
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        for h in self.core.health.values():
            st = DiagnosticStatus()
            st.name = f"hexapod_driver: {h.name} (id {h.servo_id})"
            st.hardware_id = f"ax12a-{h.servo_id}"
            if h.missing:
                st.level, st.message = DiagnosticStatus.ERROR, f"not answering: {h.message}"
            elif h.faults:
                st.level, st.message = DiagnosticStatus.ERROR, "faults: " + ", ".join(h.faults)
            elif h.comm_errors:
                st.level, st.message = DiagnosticStatus.WARN, f"{h.comm_errors} communication errors"
            else:
                st.level, st.message = DiagnosticStatus.OK, "ok"
            vals = {"comm_errors": str(h.comm_errors), "recoveries": str(h.recoveries),
                    "error_bits": ",".join(h.faults) or "none", "safe_state": str(self.core.safe)}
            if h.status is not None:
                vals.update(voltage_v=f"{ax12.voltage_v(h.status.voltage_raw):.1f}",
                            temperature_c=str(h.status.temperature_c),
                            load=f"{ax12.load_fraction(h.status.load_raw):+.3f}",
                            position_deg=f"{math.degrees(self.cal[h.name].from_ticks(h.status.position)):.2f}")
            st.values = [KeyValue(key=k, value=v) for k, v in vals.items()]
            arr.status.append(st)
        self.pub_diag.publish(arr)

    def close(self) -> None:
        """Stop the bus thread (it finishes its transfer), then apply the shutdown policy."""
        self._stop.set()
        self._wake.set()
        self._thread.join(2.0)
        try:
            self.core.shutdown(self.shutdown_policy)
        finally:
            self.bus.close()


def main(args=None) -> None:
    rclpy.init(args=args)
    node = None
    try:
        node = DriverNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (BusError, ValueError) as exc:
        print(f"driver_node: {exc}")
        raise SystemExit(1) from None
    finally:
        if node is not None:
            node.close()
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
