"""Driver core, ROS-agnostic: start-up, the control step (approach, trajectory, stop ramp, limits),
round-robin feedback, faults, safe state, port loss and recovery, shutdown.

This module holds the state, the trajectories, the control step, the safe state and the shutdown;
`servo_io.ServoIO` (a mixin of DriverCore) the start-up, feedback reads, fault handling and recovery.

Units: joint angles in rad (joint frame), times in monotonic s. All bus traffic
happens in the caller's thread (one bus thread); `lock` guards the state that
other threads read (`snapshot`). Execution events (accepted, started, finished,
aborted, stopped) are queued in `events` for the caller to publish.
"""

from __future__ import annotations

import copy
import math
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from . import ax12
from .ax12 import JointCalibration
from .bus import Bus, BusError, PortError
from .config import DriverConfig, config_from_calibrations
from .health import ServoHealth
from .motion import APPROACH_MODES, Approach, CommandLimiter, Trajectory, TrajectoryError, plan_approach, speed_report
from .servo_io import ServoIO

SAFE_POLICIES = ("hold", "torque_off")
# A servo that has answered no read for this long (s; at least two reads, the second at once) is missing. On
# hardware a read waits about 5 ms for its reply (4 x the measured read time, at least 5 ms): three reads.
MISSING_TIMEOUT_S = 0.010
# A gap this long between two control steps (s) is a stall: the process was stopped (SIGSTOP) or starved far
# beyond a loaded machine's hiccups (0.3-0.7 s measured at load 5-11 without a raised priority).
STALL_S = 1.0
ACCEPTED, REJECTED, STARTED, FINISHED, ABORTED, STOPPED = range(6)  # ExecutionStatus.msg
STATE_NAMES = ("accepted", "rejected", "started", "finished", "aborted", "stopped")


@dataclass
class StatusEvent:
    """One change of a trajectory's execution (ExecutionStatus without ROS). Times are monotonic s."""

    state: int
    traj_id: str
    stamp: float
    start: float | None = None  # when the trajectory's time 0 is (or was) commanded
    approach_s: float = 0.0
    duration_s: float = 0.0
    points: int = 0
    tracking_error_rad: float = 0.0
    message: str = ""


@dataclass
class Execution:
    traj: Trajectory
    cols: np.ndarray  # the trajectory's joints as indices into the driver's order
    accepted: float
    approach: Approach  # from the command at acceptance to the first point, over the trajectory's joints
    started: bool = False
    note: str = ""

    @property
    def approach_s(self) -> float:
        return self.approach.duration_s

    @property
    def start(self) -> float:
        return self.accepted + self.approach_s


@dataclass
class Snapshot:
    """A consistent copy of the driver's state for diagnostics (taken under the lock)."""

    health: dict[str, ServoHealth]
    safe: bool
    safe_reason: str
    port_ok: bool
    executing: str
    tracking_error_rad: float
    stamp: float = field(default_factory=time.monotonic)


class DriverCore(ServoIO):
    """Owns the bus from one thread: start-up, control steps, feedback, faults, recovery, shutdown."""

    def __init__(self, bus: Bus, config: DriverConfig | list[JointCalibration], safe_policy: str = "hold",
                 return_delay_us: float | None = 0.0, write_angle_limits: bool = False,
                 missing_timeout_s: float = MISSING_TIMEOUT_S,
                 recovery_period_s: float = 1.0, comm_window_s: float = 10.0, approach_speed: float = 0.5,
                 approach_mode: str = "staged", stall_s: float = STALL_S, log=print):
        if safe_policy not in SAFE_POLICIES:
            raise ValueError(f"safe policy must be one of {SAFE_POLICIES}, got {safe_policy!r}")
        if approach_mode not in APPROACH_MODES:
            raise ValueError(f"approach mode must be one of {APPROACH_MODES}, got {approach_mode!r}")
        if not isinstance(config, DriverConfig):
            config = config_from_calibrations(list(config))
        self.config = config
        self.bus = bus
        self.cal = config.by_name
        self.order = config.names
        self.index = {n: i for i, n in enumerate(self.order)}
        self.safe_policy = safe_policy
        self.return_delay_us = return_delay_us
        self.write_angle_limits = write_angle_limits
        self.missing_timeout_s = missing_timeout_s  # no reply for this long (s, at least 2 reads): missing
        self.recovery_period_s = recovery_period_s
        self.comm_window_s = comm_window_s
        self.approach_speed = approach_speed
        self.approach_mode = approach_mode  # motion.plan_approach: staged (feet down, body, legs) or direct
        self.stall_s = stall_s  # a gap between control steps longer than this (s) aborts what runs
        self.stalls = 0
        self.last_stall: tuple[float, float, str] | None = None  # (monotonic s, gap s, what was done)
        self.log = log
        self.lock = threading.RLock()
        self.health = {c.name: ServoHealth(c.name, c.servo_id) for c in config.joints}
        self.lo, self.hi = config.limits_rad()
        self.limiter = CommandLimiter(np.zeros(len(self.order)), config.max_speed, config.max_accel, self.lo, self.hi)
        self.hold = self.limiter.q.copy()  # (J,) rad: where the robot rests when nothing runs
        self._speed_units = [ax12.speed_units_from_rad_s(v) for v in config.max_speed]
        self.execution: Execution | None = None
        self.stopping: str | None = None  # id of the trajectory being stopped (ramping down)
        self._stop_traj: Execution | None = None
        self._scheduled: tuple[Trajectory, float] | None = None  # (trajectory, monotonic start time)
        self.events: list[StatusEvent] = []
        self.safe = False
        self.safe_reason = ""
        self.port_ok = True
        self.tracking_error_rad = 0.0
        self._prev_ref: np.ndarray | None = None
        self._last_ctrl: float | None = None
        self._rr = 0
        self._reread: str | None = None
        self._last_recovery = -math.inf
        self.started = False  # start-up ran on an open port

    @property
    def scheduled(self) -> Trajectory | None:
        """The accepted trajectory waiting for its start time, if any."""
        return None if self._scheduled is None else self._scheduled[0]

    # ------------------------------------------------------------- trajectories
    def _event(self, state: int, traj: Trajectory, now: float, message: str = "", start: float | None = None,
               approach_s: float = 0.0) -> None:
        self.events.append(StatusEvent(state, traj.traj_id, now, start, approach_s, traj.duration_s,
                                       len(traj.times), self.tracking_error_rad, message))

    def refusal(self) -> str:
        """Why a trajectory would be refused now ('' if it would be accepted)."""
        if not self.port_ok:
            return f"bus port unavailable ({self.safe_reason}); retrying every {self.recovery_period_s:g} s"
        if self.safe:
            return f"driver is in the safe state ({self.safe_reason}); holding"
        return ""

    def accept(self, traj: Trajectory, now: float, start_at: float | None = None) -> None:
        """Start a validated trajectory: approach its first point from the present command, then run it.

        With `start_at` (monotonic s) in the future it waits until then (whatever runs goes on meanwhile).
        A running trajectory is replaced (ABORTED, 'replaced'); refused in the safe state (TrajectoryError).
        """
        with self.lock:
            why = self.refusal()
            if why:
                self._event(REJECTED, traj, now, why)
                raise TrajectoryError(why)
            self._drop_scheduled(now, f"replaced by {traj.traj_id or 'a new trajectory'}")
            if start_at is not None and start_at > now:
                self._scheduled = (traj, start_at)
                return
            self._start(traj, now)

    def _drop_scheduled(self, now: float, why: str) -> None:
        if self._scheduled is not None:
            self._event(ABORTED, self._scheduled[0], now, f"{why} before its start time")
            self._scheduled = None

    def _start(self, traj: Trajectory, now: float) -> None:
        with self.lock:
            self._end_execution(now, f"replaced by {traj.traj_id or 'a new trajectory'}")
            if self._stop_traj is not None:  # replaced while ramping down
                ex = self._stop_traj
                self._event(ABORTED, ex.traj, now, f"replaced by {traj.traj_id} while stopping", start=ex.start)
            self.stopping, self._stop_traj = None, None
            cols = np.array([self.index[n] for n in traj.joint_names], dtype=int)
            approach = plan_approach(self.limiter.q[cols], traj.positions[0], self.approach_speed,
                                     self.config.stance()[cols], self.approach_mode)
            note = speed_report(traj, self.config)
            self.execution = Execution(traj, cols, now, approach, note=note)
            msg = approach.describe() + (f"; {note}" if note else "")
            self._event(ACCEPTED, traj, now, msg, start=now + approach.duration_s, approach_s=approach.duration_s)

    def _end_execution(self, now: float, why: str) -> None:
        ex = self.execution
        if ex is not None:
            self._event(ABORTED, ex.traj, now, why, start=ex.start, approach_s=ex.approach_s)
            self.execution = None

    def stop(self, now: float) -> str:
        """Stop: ramp every joint to rest within its acceleration limit, then hold. Returns what happened."""
        with self.lock:
            self._drop_scheduled(now, "stopped")
            ex = self.execution
            if ex is None:
                if self.stopping is None:
                    self.stopping = ""
                return "no trajectory running; holding"
            self.execution = None
            self.stopping = ex.traj.traj_id
            self._stop_traj = ex
            return f"stopping {ex.traj.traj_id or 'the trajectory'}: ramping down"

    # --------------------------------------------------------------- the loop
    def _reference(self, now: float, dt: float) -> np.ndarray:
        ref = self.hold.copy()
        ex = self.execution
        if ex is None:
            return ref
        if now < ex.start:
            ref[ex.cols] = ex.approach.at(now - ex.accepted)
            return ref
        if not ex.started:
            ex.started = True
            self._event(STARTED, ex.traj, now, ex.note, start=ex.start, approach_s=ex.approach_s)
        t = now - ex.start
        ref[ex.cols] = ex.traj.at(t)
        if t >= ex.traj.duration_s:
            self.hold[ex.cols] = ex.traj.positions[-1]
            self._event(FINISHED, ex.traj, now, "", start=ex.start, approach_s=ex.approach_s)
            self.execution = None
        return ref

    def control_step(self, now: float) -> dict[int, tuple[int, int]]:
        """Advance the command by one control period and send it (one sync write); returns what was sent."""
        with self.lock:
            gap = 0.0 if self._last_ctrl is None else max(now - self._last_ctrl, 0.0)
            dt = min(gap, 0.1)
            self._last_ctrl = now
            if self.safe:
                return {}
            if gap > self.stall_s:
                self._stalled(now, gap)
                dt = 0.0
            if self._scheduled is not None and now >= self._scheduled[1]:
                traj, self._scheduled = self._scheduled[0], None
                self._start(traj, now)
            if self.stopping is not None:
                if self.limiter.stop(dt):
                    self.hold = self.limiter.q.copy()
                    ex = self._stop_traj
                    if ex is not None and self.stopping:
                        self._event(STOPPED, ex.traj, now, "ramped to rest; holding", start=ex.start,
                                    approach_s=ex.approach_s)
                    self.stopping, self._stop_traj, self._prev_ref = None, None, None
            else:
                ref = self._reference(now, dt)
                v_ref = np.zeros_like(ref) if self._prev_ref is None or dt <= 0 else (ref - self._prev_ref) / dt
                self._prev_ref = ref
                self.limiter.track(ref, v_ref, dt)
            goals = {}
            for name in self.order:
                h, c = self.health[name], self.cal[name]
                if h.missing:
                    continue
                j = self.index[name]
                goals[h.servo_id] = (c.to_ticks(float(self.limiter.q[j])), self._speed_units[j])
            try:
                self.bus.sync_write_goals(goals)
            except PortError as exc:
                self._port_lost(exc)
                return {}
            except BusError as exc:
                self.enter_safe(f"sync write failed: {exc}")
                return {}
            return goals

    def _stalled(self, now: float, gap: float) -> None:
        """The control steps stopped for `gap` s (the process was stopped or starved): the servos have
        reached the last goals sent while the trajectory's clock ran on. Whatever ran is aborted (a goal
        further along it would be a jump), and the robot holds the last command at rest; the next
        trajectory approaches from there with the approach ramp."""
        ex = self.execution or self._stop_traj
        what = (f"; {ex.traj.traj_id or 'the trajectory'} aborted" if ex is not None else "")
        reason = f"control stalled for {gap:.2f} s (limit {self.stall_s:g} s){what}; holding the last command"
        self.stalls += 1
        self.last_stall = (now, gap, reason)
        self.log(reason)
        self._end_execution(now, reason)
        if self._stop_traj is not None:
            st = self._stop_traj
            self._event(ABORTED, st.traj, now, reason, start=st.start, approach_s=st.approach_s)
        self.stopping, self._stop_traj = None, None
        self.limiter.reset(self.limiter.q)
        self.hold = self.limiter.q.copy()
        self._prev_ref = None

    def enter_safe(self, reason: str) -> None:
        with self.lock:
            if not self.safe:
                self.log(f"safe state ({self.safe_policy}): {reason}")
            self.safe, self.safe_reason = True, reason
            now = time.monotonic()
            self._end_execution(now, f"safe state: {reason}")
            self._drop_scheduled(now, f"safe state: {reason}")
            ex = self._stop_traj
            if ex is not None:
                self._event(ABORTED, ex.traj, now, f"safe state while stopping: {reason}", start=ex.start)
            self.stopping, self._stop_traj = None, None
            if not self.port_ok:
                return
            try:
                if self.safe_policy == "torque_off":
                    self.set_torque(False)
                else:  # hold: keep every answering servo at its present position
                    self._hold_present()
                    goals = {}
                    for name in self.order:
                        h, c = self.health[name], self.cal[name]
                        if not h.missing and h.status is not None:
                            j = self.index[name]
                            goals[h.servo_id] = (c.to_ticks(float(self.limiter.q[j])), self._speed_units[j])
                    self.bus.sync_write_goals(goals)
            except PortError as exc:
                self._port_lost(exc)
            except BusError:
                pass

    def end_all(self, why: str) -> None:
        """ABORT what runs and what is scheduled, with `why` (the events are queued)."""
        with self.lock:
            now = time.monotonic()
            self._end_execution(now, why)
            self._drop_scheduled(now, why)

    def shutdown(self, policy: str, patience_s: float = 1.0) -> tuple[bool, str]:
        """Stop: 'torque_off' releases every servo, 'hold' keeps the last goals (torque on). A servo whose
        write got no answer is written again until `patience_s` has passed (a late reply is not a servo that
        kept its torque). Returns (done on every servo, what was done): 'shutdown policy torque_off applied to
        N servos' or what could not be done."""
        with self.lock:
            self.end_all(f"driver shutting down (shutdown policy {policy})")
            if policy != "torque_off":
                return True, f"shutdown policy {policy} applied: the servos keep their last goals, torque on"
            if not self.port_ok:
                return False, f"shutdown policy torque_off NOT applied: the port is unavailable ({self.safe_reason})"
            done, todo = 0, list(self.order)
            end = time.monotonic() + patience_s
            while todo:
                failed = []
                for name in todo:
                    h = self.health[name]
                    try:  # every servo, answering or not: a write that is lost costs only its timeout
                        self.bus.write(h.servo_id, ax12.TORQUE_ENABLE, 0)
                        done += 1
                    except PortError as exc:
                        rest = len(self.order) - done
                        return False, (f"shutdown policy torque_off applied to {done} of {len(self.order)} servos; "
                                       f"port gone ({exc.what}): {rest} not released")
                    except BusError:
                        failed.append(name)
                todo = failed
                if not todo or time.monotonic() >= end:
                    break
                time.sleep(0.02)  # a starved chain: give it a moment before the next round
            failed = [f"{n} (id {self.health[n].servo_id})" for n in todo]
            if failed:
                return False, (f"shutdown policy torque_off applied to {done} of {len(self.order)} servos; no answer "
                               "from " + ", ".join(failed))
            return True, f"shutdown policy torque_off applied to {done} servos"

    # ------------------------------------------------------------- feedback out
    def snapshot(self) -> Snapshot:
        with self.lock:
            ex = self.execution
            executing = ("approaching " if ex and not ex.started else "running ") + ex.traj.traj_id if ex else (
                "stopping" if self.stopping is not None else "idle")
            return Snapshot(copy.deepcopy(self.health), self.safe, self.safe_reason, self.port_ok, executing,
                            self.tracking_error_rad)

    def drain_events(self) -> list[StatusEvent]:
        with self.lock:
            out, self.events = self.events, []
            return out
