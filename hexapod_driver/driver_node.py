"""driver_node: joint_trajectory in, AX-12A goal positions out; joint_states, diagnostics and
execution_status back; ~/stop service.

A thin ROS adapter over `loop.DriverLoop` (scheduler) and `driver.DriverCore`.
One bus thread owns the port. The ROS thread only sizes, parses and validates
incoming trajectories (a serialized message's point count is read before it
is deserialized, so a huge one is refused cheaply) and hands them over.
An empty trajectory or ~/stop ramps to rest and holds. Parameters: see
PARAMS below (node_params: a descriptor each; read-only ones need a restart).
Shutdown (SIGINT, SIGTERM; node_main.run_node ignores later signals) applies
the shutdown policy within a bounded time.
"""

from __future__ import annotations

import math
import sys
import threading
import time
import traceback
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from contact_planner_interfaces.msg import ExecutionStatus
from hexapod_driver import node_params
from hexapod_driver.node_main import run_node
from hexapod_driver.node_params import BOOL, FLOAT, INT, STRING, Param
from hexapod_driver.robot_file import quote

from . import ax12
from .bus import DynamixelBus, MockBus
from .config import load_driver_config
from .driver import ACCEPTED, MISSING_TIMEOUT_S, REJECTED, STALL_S, STARTED, DriverCore, StatusEvent
from .health import bus_budget, usb_latency_timer_ms
from .loop import DriverLoop
from .motion import APPROACH_MODES, TrajectoryError, validate_trajectory
from .trajectory_msg import cdr_peek, cdr_to_arrays, from_msg, msg_id, stamp_id

# every parameter: default, type, description, range or choices, live-changeable (else read-only)
PARAMS: dict[str, Param] = {
    "port": Param("/dev/ttyUSB0", STRING, "serial device of the Dynamixel bus", live=False),
    "baudrate": Param(1_000_000, INT, "bus baud rate (bit/s)", 9600, 4_500_000, live=False),
    "robot": Param("hexapod", STRING, "robot name or robot YAML path; only its `joints` section is read",
                   live=False),
    "mock": Param(False, BOOL, "use the in-memory bus instead of a port", live=False),
    "control_rate": Param(50.0, FLOAT, "goal sync writes per second (Hz)", 1.0, 500.0),
    "feedback_rate": Param(10.0, FLOAT, "status reads per servo per second (Hz, round robin)", 0.1, 200.0),
    "safe_policy": Param("hold", STRING, "on a fault: hold the present pose or torque_off",
                         choices=("hold", "torque_off"), live=False),
    "shutdown_policy": Param("torque_off", STRING, "at shutdown: torque_off or hold", choices=("torque_off", "hold"),
                             live=False),
    "return_delay_us": Param(0.0, FLOAT, "servo return delay to set at start-up (us); negative leaves it",
                             -1.0, 508.0, live=False),
    "write_angle_limits": Param(False, BOOL, "write the joint limits into the servos' CW/CCW limits", live=False),
    "latency_timer_ms": Param(-1.0, FLOAT, "USB latency timer (ms) for the first reply wait; negative: sysfs or 16",
                              -1.0, 255.0, live=False),
    "reply_wait_ms": Param(0.0, FLOAT, "wait for one reply (ms); 0: 4 x the measured read time, at least 5 ms",
                           0.0, 100.0, live=False),
    "missing_timeout_ms": Param(MISSING_TIMEOUT_S * 1e3, FLOAT, "a servo that answers no read for this long (ms; at "
                                "least two reads, the second at once) is missing: safe state", 1.0, 5000.0, live=False),
    "approach_speed": Param(0.5, FLOAT, "joint speed of the approach to a trajectory's first point (rad/s)",
                            0.01, 6.0),
    "approach_mode": Param("staged", STRING, "approach to the first point: staged (feet down, then the body "
                           "joints, then the leg joints) or direct (all joints together)", choices=APPROACH_MODES),
    "max_trajectory_points": Param(100_000, INT, "larger trajectories are refused", 1, 10_000_000, live=False),
    "max_lead_s": Param(30.0, FLOAT, "a trajectory whose header stamp is further ahead than this (s) is refused",
                        0.0, 3600.0, live=False),
    "recovery_period_s": Param(1.0, FLOAT, "seconds between recovery attempts in the safe state", 0.05, 60.0),
    "comm_window_s": Param(10.0, FLOAT, "communication errors count towards WARN for this many seconds",
                           0.1, 3600.0),
    "watchdog_s": Param(0.5, FLOAT, "the node reports STALE when the bus thread has not run for this long (s)",
                        0.05, 60.0, live=False),
    "stall_s": Param(STALL_S, FLOAT, "a gap this long between two control steps (s: the process was stopped or "
                     "starved) aborts the running trajectory and holds the last command", 0.1, 60.0, live=False),
}
# live parameters that change how the robot moves: refused while a trajectory runs, approaches or ramps down
IDLE_ONLY = ("control_rate", "feedback_rate", "approach_speed", "approach_mode")


class DriverNode(Node):
    def __init__(self, **kwargs):
        super().__init__("driver_node", **kwargs)
        self._ready = False
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.p: dict[str, Any] = node_params.declare(self, PARAMS)
        p = self.p
        self.config = load_driver_config(p["robot"])
        ids = [c.servo_id for c in self.config.joints]
        sysfs_latency = usb_latency_timer_ms(p["port"])
        latency = p["latency_timer_ms"] if p["latency_timer_ms"] >= 0 else sysfs_latency
        self.bus = MockBus(ids) if p["mock"] else DynamixelBus(p["port"], p["baudrate"], latency_timer_ms=latency)
        rd = p["return_delay_us"]
        self.core = DriverCore(self.bus, self.config, p["safe_policy"], return_delay_us=None if rd < 0 else rd,
                               write_angle_limits=p["write_angle_limits"],
                               missing_timeout_s=p["missing_timeout_ms"] / 1e3, stall_s=p["stall_s"],
                               recovery_period_s=p["recovery_period_s"],
                               comm_window_s=p["comm_window_s"], approach_speed=p["approach_speed"],
                               approach_mode=p["approach_mode"],
                               log=lambda m: self.get_logger().warn(m))
        log = self.get_logger()
        if self.core.open():
            for w in self.core.startup():
                log.warn(w)
            med, wait = self.core.tune_reply_wait()
            if p["reply_wait_ms"] > 0:
                wait = p["reply_wait_ms"]
                self.bus.set_reply_wait_ms(wait)
            self.budget = bus_budget(len(ids), p["control_rate"], p["feedback_rate"], p["baudrate"], med,
                                     sysfs_latency, max(rd, 0.0))
            b = self.budget
            log.info(f"bus budget: sync write {b.sync_bytes} B x {b.control_rate_hz:g} Hz, {b.servos} reads of "
                     f"{b.read_bytes} B x {b.feedback_rate_hz:g} Hz; {b.bytes_per_s:.0f} B/s = {b.wire_fraction:.1%} "
                     f"of the wire, measured read {b.read_time_ms:.2f} ms (reply wait {wait:.1f} ms), bus busy "
                     f"{b.busy_fraction:.0%}")
            for w in b.warnings:
                log.warn(w)
        else:
            log.error(f"{self.core.safe_reason}: retrying every {p['recovery_period_s']:g} s")

        self.pub_state = self.create_publisher(JointState, "joint_states", 10)
        self.pub_diag = self.create_publisher(DiagnosticArray, "diagnostics", 10)
        self.pub_status = self.create_publisher(ExecutionStatus, "execution_status", 50)
        # parsing a big trajectory must not hold up ~/stop, parameters or diagnostics: its own group
        self.create_subscription(JointTrajectory, "joint_trajectory", self.on_trajectory, 10, raw=True,
                                 callback_group=MutuallyExclusiveCallbackGroup())
        self.create_service(Trigger, "~/stop", self.on_stop)
        self.loop = DriverLoop(self.core, p["control_rate"], p["feedback_rate"], on_state=self.publish_state,
                               on_status=self.publish_status)
        self._stop = threading.Event()
        self._thread_done = threading.Event()
        self._crash = "no reason"
        # the trajectory submitted last, until it ends: its id and its ACCEPTED (None while it waits for its
        # start time). The same trajectory (same non-zero stamp) arriving again meanwhile is not restarted: a
        # sender that resends because it did not hear the answer (a subscription matched late) gets the
        # ACCEPTED again
        self._live: tuple[str, StatusEvent | None] | None = None
        self._thread = threading.Thread(target=self._bus_thread, name="dynamixel-bus", daemon=True)
        self._thread.start()
        self.create_timer(0.5, self.publish_diagnostics)
        self._ready = True

    # ------------------------------------------------------------ parameters
    def _on_set_parameters(self, params) -> SetParametersResult:
        new = {}
        for prm in params:
            if prm.name not in PARAMS:
                continue
            v, why = node_params.check(prm.name, PARAMS[prm.name], prm.value)
            if why:
                return SetParametersResult(successful=False, reason=why)
            new[prm.name] = v
        if not self._ready:
            return SetParametersResult(successful=True)
        moving = [k for k in new if k in IDLE_ONLY and new[k] != self.p[k]]
        if moving and not self.loop.idle:
            return SetParametersResult(successful=False, reason=(
                f"{', '.join(moving)} cannot change while a trajectory runs ({self.core.snapshot().executing}): "
                "stop it first (~/stop)"))
        rates = (new.get("control_rate", self.p["control_rate"]), new.get("feedback_rate", self.p["feedback_rate"]))
        self.p.update(new)
        self.loop.set_rates(*rates)
        core = self.core
        with core.lock:
            core.approach_speed = self.p["approach_speed"]
            core.approach_mode = self.p["approach_mode"]
            core.recovery_period_s = self.p["recovery_period_s"]
            core.comm_window_s = self.p["comm_window_s"]
        return SetParametersResult(successful=True)

    # ------------------------------------------------- ROS thread: parse, check, hand over
    def _reject(self, traj_id: str, why: str, points: int = 0) -> None:
        self.get_logger().error(f"trajectory {traj_id} rejected, holding: {why}")
        self.publish_status(StatusEvent(REJECTED, traj_id, time.monotonic(), points=points, message=why))

    def on_trajectory(self, data: bytes) -> None:
        """A serialized JointTrajectory: size and id from its bytes, arrays by strides (the message is
        deserialized point by point only if its points differ in shape), then the driver's rules. A message
        that cannot be read is REJECTED with the reason (one log line, no traceback)."""
        try:
            self._on_trajectory(data)
        except Exception as exc:  # noqa: BLE001 - malformed CDR: the reason, not a traceback
            peek = None
            try:
                peek = cdr_peek(data)
            except Exception:  # noqa: BLE001 - not even the header can be read
                pass
            tid = stamp_id(*peek[0]) if peek else "?"
            self._reject(tid, f"malformed message ({len(data)} bytes): {type(exc).__name__}: {quote(exc, 120)}")

    def _on_trajectory(self, data: bytes) -> None:
        peek = cdr_peek(data)
        cap = self.p["max_trajectory_points"]
        tid = stamp_id(*peek[0]) if peek else "?"
        stamp = peek[0] if peek else None
        live = self._live
        if live is not None and stamp and stamp != (0, 0) and live[0] == tid:
            self.get_logger().info(f"trajectory {tid} received again while it runs: not restarted"
                                   + (", its ACCEPTED repeated" if live[1] else ""))
            if live[1] is not None:
                self.publish_status(live[1])
            return
        if peek is not None and peek[1] > cap:
            self._reject(tid, f"{peek[1]} points exceed the cap of {cap} (parameter max_trajectory_points)", peek[1])
            return
        try:
            arrays = cdr_to_arrays(data)
            if arrays is None:
                msg = deserialize_message(data, JointTrajectory)
                tid = msg_id(msg)
                stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
                names, times, positions = from_msg(msg)
            else:
                _, names, times, positions = arrays
            if len(times) == 0:
                self.loop.request_stop()
                self.get_logger().info("empty trajectory: stopping")
                return
            traj = validate_trajectory(names, times, positions, self.config, cap, traj_id=tid)
        except (TrajectoryError, ValueError) as exc:
            self._reject(tid, str(exc), peek[1] if peek else 0)
            return
        why = self.core.refusal()
        if why:
            self._reject(tid, why, len(times))
            return
        ahead_s = self._ahead_s(stamp)
        if ahead_s > self.p["max_lead_s"]:
            self._reject(tid, f"start {ahead_s:.3g} s ahead exceeds the maximum lead of {self.p['max_lead_s']:g} s "
                              "(parameter max_lead_s; stamp 0 starts on arrival)", len(times))
            return
        self._live = (tid, None)
        self.loop.submit(traj, time.monotonic() + ahead_s if ahead_s > 0 else None)

    def _ahead_s(self, stamp: tuple[int, int] | None) -> float:
        """How far (s) a header stamp (ROS time) is in the future; 0 for none, a zero or a past stamp."""
        if not stamp or stamp == (0, 0):
            return 0.0
        return max((stamp[0] * 1_000_000_000 + stamp[1] - self.get_clock().now().nanoseconds) / 1e9, 0.0)

    def on_stop(self, request, response):
        snap = self.core.snapshot()
        self.loop.request_stop()
        response.success = True
        response.message = f"stopping ({snap.executing}): ramping to rest, then holding"
        return response

    # ------------------------------------------------------------ bus thread
    def _bus_thread(self) -> None:
        """The loop, restarted after any unexpected exception (safe state, ERROR on diagnostics, the traceback
        in the log); at the end the shutdown policy, its outcome logged."""
        def crashed(exc: BaseException) -> None:
            tb = "".join(traceback.format_exception(exc)).rstrip()
            self.get_logger().error(f"bus thread error, safe state, restarting the loop "
                                    f"({self.loop.crashes} so far): {self.loop.last_crash}\n{tb}")
        try:
            self.loop.run_supervised(self._stop, on_crash=crashed)
        except BaseException as exc:  # noqa: BLE001 - only a non-Exception gets here: reported as STALE
            self._crash = f"{type(exc).__name__}: {exc}"
            raise
        finally:
            if self._stop.is_set():
                self._shutdown_policy()
                self._thread_done.set()

    def _shutdown_policy(self) -> None:
        """Answer what runs (ABORTED, published first: delivered while the torque goes off), apply the shutdown
        policy and log what was done."""
        policy = self.p["shutdown_policy"]
        self.core.end_all(f"driver shutting down (shutdown policy {policy})")
        events = self.core.drain_events()
        for ev in events:
            try:
                self.publish_status(ev)
            except Exception:  # noqa: BLE001 - the context may be going down with the node
                pass
        complete, outcome = self.core.shutdown(policy)
        log = self.get_logger()
        (log.info if complete else log.error)(outcome)
        if events:
            try:  # reliable delivery of the answers before the node goes
                self.pub_status.wait_for_all_acked(Duration(seconds=0.5))
            except Exception:  # noqa: BLE001 - as above
                pass

    def publish_state(self, js: tuple) -> None:
        names, pos, vel, eff = js
        msg = JointState()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.name, msg.position, msg.velocity, msg.effort = names, pos, vel, eff
        self.pub_state.publish(msg)

    def _ros_time(self, mono: float):
        ns = self.get_clock().now().nanoseconds - int(round((time.monotonic() - mono) * 1e9))
        return rclpy.time.Time(nanoseconds=max(ns, 0)).to_msg()

    def publish_status(self, ev: StatusEvent) -> None:
        live = self._live
        if live is not None and ev.traj_id == live[0]:
            if ev.state == ACCEPTED:
                self._live = (live[0], ev)
            elif ev.state != STARTED:
                self._live = None  # it ended (or was rejected): the same trajectory again runs anew
        msg = ExecutionStatus()
        msg.header.stamp = self._ros_time(ev.stamp)
        msg.state = ev.state
        msg.trajectory_id = ev.traj_id
        if ev.start is not None:
            msg.start_stamp = self._ros_time(ev.start)
        msg.approach_s, msg.duration_s = float(ev.approach_s), float(ev.duration_s)
        msg.points = int(ev.points)
        msg.tracking_error_rad = float(ev.tracking_error_rad)
        msg.message = ev.message
        self.pub_status.publish(msg)

    def publish_diagnostics(self) -> None:
        self.pub_diag.publish(self.diagnostics())

    def diagnostics(self) -> DiagnosticArray:
        """The node-level status (watchdog, port, safe state) and one status per servo."""
        snap = self.core.snapshot()
        now = time.monotonic()
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        node = DiagnosticStatus(name="hexapod_driver: bus", hardware_id=str(self.p["port"]))
        lag = now - self.loop.heartbeat
        p50, p99, n = self.loop.period_stats(last=int(5 * self.loop.control_rate))  # the last 5 s
        if not self.bus_thread_alive or lag > self.p["watchdog_s"]:
            node.level = DiagnosticStatus.STALE
            node.message = (f"bus thread stopped ({self._crash})"
                            if not self.bus_thread_alive else f"bus thread stalled for {lag:.2f} s")
        elif not snap.port_ok:
            node.level, node.message = DiagnosticStatus.ERROR, f"port unavailable: {snap.safe_reason}"
        elif snap.safe:
            node.level, node.message = DiagnosticStatus.ERROR, f"safe state: {snap.safe_reason}"
        elif self.loop.crashes and now - self.loop.last_crash_at < self.p["comm_window_s"]:
            node.level = DiagnosticStatus.WARN
            node.message = (f"bus thread restarted {now - self.loop.last_crash_at:.1f} s ago after "
                            f"{self.loop.last_crash}; {snap.executing}")
        elif self.core.last_stall is not None and now - self.core.last_stall[0] < self.p["comm_window_s"]:
            at, _, what = self.core.last_stall
            node.level, node.message = DiagnosticStatus.WARN, f"{now - at:.1f} s ago: {what}; {snap.executing}"
        else:
            node.level, node.message = DiagnosticStatus.OK, f"ok, {snap.executing}"
        vals = {"safe_state": str(snap.safe), "safe_reason": snap.safe_reason, "port_ok": str(snap.port_ok),
                "executing": snap.executing, "tracking_error_deg": f"{math.degrees(snap.tracking_error_rad):.2f}",
                "control_period_p50_ms": f"{p50 * 1e3:.2f}", "control_period_p99_ms": f"{p99 * 1e3:.2f}",
                "bus_thread_lag_s": f"{lag:.3f}", "bus_thread_restarts": str(self.loop.crashes),
                "last_bus_thread_error": self.loop.last_crash, "control_stalls": str(self.core.stalls)}
        node.values = [KeyValue(key=k, value=v) for k, v in vals.items()]
        arr.status.append(node)
        for h in snap.health.values():
            st = DiagnosticStatus(name=f"hexapod_driver: {h.name} (id {h.servo_id})", hardware_id=f"ax12a-{h.servo_id}")
            level, st.message = h.level(now, self.p["comm_window_s"])
            st.level = bytes([level])
            vals = {"comm_errors_window": str(h.comm_errors_in(now, self.p["comm_window_s"])),
                    "comm_errors_total": str(h.comm_errors_total), "recoveries": str(h.recoveries),
                    "error_bits": ",".join(h.faults) or "none", "safe_state": str(snap.safe)}
            if h.status is not None:
                vals.update(voltage_v=f"{ax12.voltage_v(h.status.voltage_raw):.1f}",
                            temperature_c=str(h.status.temperature_c),
                            load=f"{ax12.load_fraction(h.status.load_raw):+.3f}",
                            position_deg=f"{math.degrees(self.config.by_name[h.name].from_ticks(h.status.position)):.2f}")
            st.values = [KeyValue(key=k, value=v) for k, v in vals.items()]
            arr.status.append(st)
        return arr

    @property
    def bus_thread_alive(self) -> bool:
        """Whether the bus thread runs (it restarts the loop after a crash; False once it stopped)."""
        return self._thread.is_alive()

    def destroy_node(self) -> None:
        self.close()
        super().destroy_node()

    def close(self, timeout_s: float = 3.0) -> None:
        """Stop the bus thread, which applies the shutdown policy as its last act; bounded by timeout_s.
        If the thread is dead or stuck, apply the policy from here. Runs once."""
        if self._stop.is_set():
            return
        self._stop.set()
        self.loop.wake()
        alive = self.bus_thread_alive
        if not self._thread_done.wait(timeout_s if alive else 0.0) and self.core.lock.acquire(timeout=1.0):
            try:
                self._shutdown_policy()
            finally:
                self.core.lock.release()
        self.bus.close()


def main(args=None) -> None:
    """Spin until SIGINT/SIGTERM (node_main.run_node: later signals are ignored); then stop the bus thread and
    apply the shutdown policy (destroy_node), bounded in time."""
    sys.setswitchinterval(0.001)  # the bus thread gets the GIL within 1 ms while the ROS thread parses
    try:
        code = run_node(DriverNode, args, threads=2, shutdown_timeout_s=6.0)
    except Exception as exc:  # noqa: BLE001 - a start-up error: one line, not a traceback
        print(f"driver_node: {exc}", file=sys.stderr)
        code = 1
    if code:
        raise SystemExit(code)


if __name__ == "__main__":
    main()
