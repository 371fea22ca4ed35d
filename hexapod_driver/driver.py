"""Driver core, ROS-agnostic: trajectory validation and interpolation, start-up, the
control step, round-robin feedback, faults, safe state, and the bus-budget check.

Units: joint angles in rad (joint frame), times in s. All bus traffic happens in
the caller's thread (the node's single bus thread).
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field

import numpy as np

from . import ax12
from .ax12 import JointCalibration
from .bus import Bus, BusError, ServoStatus, read_bytes, sync_write_bytes

SAFE_POLICIES = ("hold", "torque_off")


class TrajectoryError(ValueError):
    """A trajectory that is rejected; the robot holds."""


@dataclass
class Trajectory:
    """Validated set-points: joint names, times (T,) s from start (increasing), positions (T, J) rad."""

    joint_names: list[str]
    times: np.ndarray
    positions: np.ndarray
    start: float = 0.0  # monotonic clock time of times == 0


def validate_trajectory(joint_names: list[str], times, positions, calibrations: dict[str, JointCalibration]
                        ) -> Trajectory:
    """Check names, shapes, finiteness, monotonic times and joint limits; raise TrajectoryError."""
    names = list(joint_names)
    if not names:
        raise TrajectoryError("no joint names")
    if len(set(names)) != len(names):
        raise TrajectoryError("duplicate joint names")
    unknown = [n for n in names if n not in calibrations]
    if unknown:
        raise TrajectoryError(f"unknown joints {unknown} (known: {sorted(calibrations)})")
    t = np.asarray(times, float)
    q = np.asarray(positions, float)
    if t.ndim != 1 or len(t) == 0:
        raise TrajectoryError("no points")
    if q.shape != (len(t), len(names)):
        raise TrajectoryError(f"positions have shape {q.shape}, expected {(len(t), len(names))}")
    if not (np.isfinite(t).all() and np.isfinite(q).all()):
        raise TrajectoryError("non-finite time or position")
    if t[0] < 0 or np.any(np.diff(t) <= 0):
        raise TrajectoryError("times must be >= 0 and strictly increasing")
    for j, n in enumerate(names):
        c = calibrations[n]
        lo, hi = math.radians(c.min_deg), math.radians(c.max_deg)
        bad = (q[:, j] < lo - 1e-9) | (q[:, j] > hi + 1e-9)
        if bad.any():
            k = int(np.argmax(bad))
            raise TrajectoryError(f"{n} point {k}: {math.degrees(q[k, j]):.2f} deg outside "
                                  f"[{c.min_deg}, {c.max_deg}]")
    return Trajectory(names, t, q)


def interpolate(traj: Trajectory, t: float, hold: dict[str, float]) -> tuple[dict[str, float], bool]:
    """Set-points at trajectory time t (s): linear between points, from the hold pose before the first.

    Returns the set-points and whether the trajectory has finished.
    """
    out = {}
    t0 = traj.times[0]
    for j, n in enumerate(traj.joint_names):
        col = traj.positions[:, j]
        if t < t0 and t0 > 0:
            a = max(t, 0.0) / t0
            out[n] = (1 - a) * hold.get(n, col[0]) + a * col[0]
        else:
            out[n] = float(np.interp(t, traj.times, col))
    return out, t >= traj.times[-1]


@dataclass
class ServoHealth:
    name: str
    servo_id: int
    status: ServoStatus | None = None
    comm_errors: int = 0
    consecutive_errors: int = 0
    faults: list[str] = field(default_factory=list)
    missing: bool = False
    recoveries: int = 0
    message: str = ""


@dataclass
class BudgetReport:
    control_rate_hz: float
    feedback_rate_hz: float
    servos: int
    sync_bytes: int
    read_bytes: int
    bytes_per_s: float
    wire_fraction: float
    read_time_ms: float
    latency_timer_ms: float | None
    return_delay_us: float
    busy_fraction: float
    warnings: list[str]


def usb_latency_timer_ms(port: str) -> float | None:
    """The USB-serial adapter's latency timer (ms) from sysfs on Linux, or None."""
    try:
        tty = os.path.basename(os.path.realpath(port))
        with open(f"/sys/bus/usb-serial/devices/{tty}/latency_timer") as f:
            return float(f.read().strip())
    except (OSError, ValueError):
        return None


class DriverCore:
    """Owns the bus from one thread: start-up, control steps, feedback, faults, shutdown."""

    def __init__(self, bus: Bus, calibrations: list[JointCalibration], safe_policy: str = "hold",
                 return_delay_us: float | None = 0.0, write_angle_limits: bool = False,
                 missing_after: int = 3, recovery_period_s: float = 1.0, log=print):
        if safe_policy not in SAFE_POLICIES:
            raise ValueError(f"safe policy must be one of {SAFE_POLICIES}, got {safe_policy!r}")
        self.bus = bus
        self.cal = {c.name: c for c in calibrations}
        self.order = [c.name for c in calibrations]
        self.safe_policy = safe_policy
        self.return_delay_us = return_delay_us
        self.write_angle_limits = write_angle_limits
        self.missing_after = missing_after
        self.recovery_period_s = recovery_period_s
        self.log = log
        self.health = {c.name: ServoHealth(c.name, c.servo_id) for c in calibrations}
        self.hold: dict[str, float] = {}
        self.goal: dict[str, float] = {}
        self.trajectory: Trajectory | None = None
        self.safe = False
        self.safe_reason = ""
        self._rr = 0
        self._last_recovery = 0.0
        self.torque_on = False

    # ----------------------------------------------------------------- start-up
    def startup(self) -> list[str]:
        """Ping all servos, configure, check limits, read the pose, torque on. Returns warnings."""
        warnings = []
        missing = []
        for name in self.order:
            h = self.health[name]
            try:
                model = self.bus.ping(h.servo_id)
                if model != ax12.MODEL_NUMBER_AX12A:
                    warnings.append(f"{name} (id {h.servo_id}): model number {model}, expected 12 (AX-12A)")
            except BusError as exc:
                h.missing, h.message = True, f"no answer to ping ({exc.what})"
                missing.append(f"{name} (id {h.servo_id})")
        if missing:
            self.enter_safe(f"servos not answering at start-up: {', '.join(missing)}")
        for name in self.order:
            h, c = self.health[name], self.cal[name]
            if h.missing:
                continue
            try:
                if self.return_delay_us is not None:
                    self.bus.write(h.servo_id, ax12.RETURN_DELAY_TIME, int(round(self.return_delay_us / 2)))
                lo, hi = c.tick_limits()
                if self.write_angle_limits:
                    self.bus.write(h.servo_id, ax12.CW_ANGLE_LIMIT, lo)
                    self.bus.write(h.servo_id, ax12.CCW_ANGLE_LIMIT, hi)
                cw, _ = self.bus.read(h.servo_id, ax12.CW_ANGLE_LIMIT)
                ccw, _ = self.bus.read(h.servo_id, ax12.CCW_ANGLE_LIMIT)
                if cw == 0 and ccw == 0:
                    warnings.append(f"{name}: servo is in wheel mode (CW = CCW = 0)")
                elif cw > lo or ccw < hi:
                    warnings.append(f"{name}: servo angle limits [{cw}, {ccw}] ticks are narrower than the joint "
                                    f"limits [{lo}, {hi}]: goals outside them will be refused")
                st = self.bus.read_status(h.servo_id)
                h.status = st
                self.hold[name] = self._clamp(name, c.from_ticks(st.position))
            except BusError as exc:
                h.missing, h.message = True, str(exc)
                self.enter_safe(f"{name}: {exc}")
        self.goal = dict(self.hold)
        if not self.safe:
            self.set_torque(True)
        return warnings

    def _clamp(self, name: str, angle: float) -> float:
        c = self.cal[name]
        return min(max(angle, math.radians(c.min_deg)), math.radians(c.max_deg))

    def set_torque(self, on: bool) -> None:
        for name in self.order:
            h = self.health[name]
            if h.missing:
                continue
            try:
                self.bus.write(h.servo_id, ax12.TORQUE_ENABLE, int(on))
            except BusError as exc:
                self._comm_failure(name, exc)
        self.torque_on = on

    # ------------------------------------------------------------- trajectories
    def accept(self, traj: Trajectory, now: float) -> None:
        """Start a validated trajectory at monotonic time `now` (refused in the safe state)."""
        if self.safe:
            raise TrajectoryError(f"driver is in the safe state ({self.safe_reason}); holding")
        traj.start = now
        self.hold = dict(self.goal)
        self.trajectory = traj

    # --------------------------------------------------------------- the loop
    def control_step(self, now: float) -> dict[int, tuple[int, int]]:
        """Compute and send this cycle's goals (sync write); returns what was sent."""
        if self.safe:
            return {}
        if self.trajectory is not None:
            sp, done = interpolate(self.trajectory, now - self.trajectory.start, self.hold)
            self.goal.update(sp)
            if done:
                self.trajectory = None
        goals = {}
        for name in self.order:
            h, c = self.health[name], self.cal[name]
            if h.missing or name not in self.goal:
                continue
            goals[h.servo_id] = (c.to_ticks(self.goal[name]), 0)
        try:
            self.bus.sync_write_goals(goals)
        except BusError as exc:
            self.enter_safe(f"sync write failed: {exc}")
            return {}
        return goals

    def feedback_step(self, now: float) -> ServoHealth | None:
        """Read the next servo in round-robin order; check its faults."""
        if not self.order:
            return None
        name = self.order[self._rr % len(self.order)]
        self._rr += 1
        h = self.health[name]
        if h.missing:
            self._maybe_recover(now)
            return h
        try:
            st = self.bus.read_status(h.servo_id)
        except BusError as exc:
            self._comm_failure(name, exc)
            return h
        h.status, h.consecutive_errors = st, 0
        h.faults = st.faults
        if {"overload", "overheating"} & set(h.faults):
            self.enter_safe(f"{name} (id {h.servo_id}) reports {', '.join(h.faults)}")
        self._maybe_recover(now)
        return h

    def _comm_failure(self, name: str, exc: BusError) -> None:
        h = self.health[name]
        h.comm_errors += 1
        h.consecutive_errors += 1
        h.message = str(exc)
        if h.consecutive_errors >= self.missing_after and not h.missing:
            h.missing = True
            self.enter_safe(f"{name} (id {h.servo_id}) stopped answering ({exc.what})")

    def enter_safe(self, reason: str) -> None:
        if not self.safe:
            self.log(f"safe state ({self.safe_policy}): {reason}")
        self.safe, self.safe_reason = True, reason
        self.trajectory = None
        if self.safe_policy == "torque_off":
            self.set_torque(False)
        else:  # hold: keep every answering servo at its present position
            goals = {}
            for name in self.order:
                h, c = self.health[name], self.cal[name]
                if not h.missing and h.status is not None:
                    self.goal[name] = self._clamp(name, c.from_ticks(h.status.position))
                    goals[h.servo_id] = (c.to_ticks(self.goal[name]), 0)
            try:
                self.bus.sync_write_goals(goals)
            except BusError:
                pass

    def _maybe_recover(self, now: float) -> None:
        """In the safe state, every recovery period: ping missing servos, restore alarm-shutdown torque."""
        if not self.safe or now - self._last_recovery < self.recovery_period_s:
            return
        self._last_recovery = now
        ok = True
        for name in self.order:
            h = self.health[name]
            try:
                if h.missing:
                    self.bus.ping(h.servo_id)
                    h.missing, h.consecutive_errors = False, 0
                    h.message = "answering again"
                st = self.bus.read_status(h.servo_id)
                h.status, h.faults = st, st.faults
                if {"overload", "overheating"} & set(st.faults):
                    ok = False
                    continue
                limit, _ = self.bus.read(h.servo_id, ax12.TORQUE_LIMIT)
                if limit == 0:  # alarm shutdown dropped it: restore from Max Torque
                    max_torque, _ = self.bus.read(h.servo_id, ax12.MAX_TORQUE)
                    self.bus.write(h.servo_id, ax12.TORQUE_LIMIT, max_torque or 1023)
                    h.recoveries += 1
                    h.message = f"torque limit restored to {max_torque or 1023} after alarm shutdown"
                    self.log(f"{name}: {h.message}")
            except BusError as exc:
                h.missing, h.message = True, str(exc)
                ok = False
        if ok:
            self.safe, self.safe_reason = False, ""
            for name in self.order:
                h = self.health[name]
                if h.status is not None:
                    self.goal[name] = self._clamp(name, self.cal[name].from_ticks(h.status.position))
            self.set_torque(True)
            self.log("recovered: all servos answer without faults; holding the present pose")

    def shutdown(self, policy: str) -> None:
        """Stop: 'torque_off' releases every servo, 'hold' keeps the last goals (torque on)."""
        self.trajectory = None
        if policy == "torque_off":
            self.set_torque(False)

    # ------------------------------------------------------------- feedback out
    def joint_state(self) -> tuple[list[str], list[float], list[float], list[float]]:
        names, pos, vel, eff = [], [], [], []
        for name in self.order:
            h, c = self.health[name], self.cal[name]
            if h.status is None:
                continue
            names.append(name)
            pos.append(c.from_ticks(h.status.position))
            vel.append(c.direction * ax12.speed_rad_s(h.status.speed_raw))
            eff.append(c.direction * ax12.load_fraction(h.status.load_raw))
        return names, pos, vel, eff

    # ------------------------------------------------------------ bus budget
    def measure_read_ms(self, samples: int = 5) -> float:
        ids = [h.servo_id for h in self.health.values() if not h.missing]
        if not ids:
            return float("nan")
        t0 = time.perf_counter()
        n = 0
        for k in range(samples):
            try:
                self.bus.read_status(ids[k % len(ids)])
                n += 1
            except BusError:
                pass
        return (time.perf_counter() - t0) / max(n, 1) * 1e3


def bus_budget(n_servos: int, control_rate_hz: float, feedback_rate_hz: float, baudrate: int,
               read_time_ms: float, latency_timer_ms: float | None, return_delay_us: float) -> BudgetReport:
    """What the requested rates cost on the wire and in time, with warnings when they do not fit.

    Control: one sync write (goal + speed, 4 bytes a servo) per cycle. Feedback:
    one 8-byte status read per servo per feedback period (round robin). A read
    costs its measured time (which includes the return delay and the USB
    turnaround); the busy fraction is the share of each second the bus is in use.
    """
    sync = sync_write_bytes(n_servos, 4)
    rd = read_bytes(8)
    per_s = control_rate_hz * sync + feedback_rate_hz * n_servos * rd
    wire = per_s * 10 / baudrate
    sync_s = sync * 10 / baudrate
    busy = control_rate_hz * sync_s + feedback_rate_hz * n_servos * read_time_ms / 1e3
    warnings = []
    if busy > 0.7:
        warnings.append(f"the bus is busy {busy:.0%} of the time (control {control_rate_hz} Hz x {sync} B, "
                        f"feedback {feedback_rate_hz} Hz x {n_servos} reads of {read_time_ms:.2f} ms): lower "
                        f"the rates, set the return delay to 0 and the USB latency timer to 1 ms")
    if latency_timer_ms is not None and latency_timer_ms != 1:
        warnings.append(f"USB latency timer is {latency_timer_ms:g} ms, not 1 ms: each read waits for it "
                        "(echo 1 > /sys/bus/usb-serial/devices/<tty>/latency_timer)")
    if return_delay_us > 100:
        warnings.append(f"return delay time {return_delay_us:.0f} us adds to every read; 0 is fastest")
    return BudgetReport(control_rate_hz, feedback_rate_hz, n_servos, sync, rd, per_s, wire, read_time_ms,
                        latency_timer_ms, return_delay_us, busy, warnings)
