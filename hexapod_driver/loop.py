"""DriverLoop: the one control/feedback scheduler, used by driver_node, the demo and the benchmark.

One thread (the caller of `run` or `step`) owns the bus. Every control period
it sends one sync write of goals; between them it reads one servo per
feedback slot (each servo `feedback_rate` times a second) and, at the
feedback rate, hands the joint state to `on_state`. Other threads hand over
validated trajectories and stop requests through `submit` / `request_stop`
(no bus traffic, no parsing in the loop) and read `heartbeat` and the control
periods. Execution events go to `on_status` from the loop's thread.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable

import numpy as np

from .driver import DriverCore, StatusEvent
from .motion import Trajectory, TrajectoryError


class DriverLoop:
    def __init__(self, core: DriverCore, control_rate: float = 50.0, feedback_rate: float = 10.0,
                 on_state: Callable[[tuple], None] | None = None,
                 on_status: Callable[[StatusEvent], None] | None = None, clock: Callable[[], float] = time.monotonic):
        self.core = core
        self.on_state = on_state
        self.on_status = on_status
        self.clock = clock
        self.set_rates(control_rate, feedback_rate)
        self._commands: deque = deque()
        self._wake = threading.Event()
        self.heartbeat = clock()
        self.periods: deque = deque(maxlen=5000)  # achieved control periods (s)
        self.read_times: deque = deque(maxlen=5000)  # feedback slot durations (s)
        now = clock()
        self._next_ctrl = self._next_fb = self._next_state = now
        self._last_ctrl: float | None = None
        self.crashes = 0  # unexpected exceptions survived by run_supervised
        self.last_crash = ""
        self.last_crash_at = -math.inf

    def set_rates(self, control_rate: float, feedback_rate: float) -> None:
        """Change the rates (Hz; feedback per servo); takes effect from the next slot."""
        if not (control_rate > 0 and feedback_rate > 0):
            raise ValueError("control_rate and feedback_rate must be positive")
        self.control_rate, self.feedback_rate = float(control_rate), float(feedback_rate)
        self._ctrl_dt = 1.0 / self.control_rate
        self._fb_dt = 1.0 / (self.feedback_rate * max(len(self.core.order), 1))

    # ------------------------------------------------------ from other threads
    def submit(self, traj: Trajectory, start_at: float | None = None) -> None:
        """Run `traj` (from `start_at`, monotonic s, if that is later)."""
        self._commands.append(("run", (traj, start_at)))
        self._wake.set()

    def wake(self) -> None:
        self._wake.set()

    def request_stop(self) -> None:
        self._commands.append(("stop", None))
        self._wake.set()

    @property
    def idle(self) -> bool:
        """Nothing queued, running or ramping down."""
        c = self.core
        return not self._commands and c.execution is None and c.stopping is None and c.scheduled is None

    def period_stats(self, last: int | None = None) -> tuple[float, float, int]:
        """(p50, p99) of the recent (or the `last`) control periods in s, and how many."""
        p = np.array(self.periods)
        if last is not None:
            p = p[-last:]
        if len(p) == 0:
            return float("nan"), float("nan"), 0
        return float(np.percentile(p, 50)), float(np.percentile(p, 99)), len(p)

    # ----------------------------------------------------------- bus thread
    def step(self) -> float:
        """Run whatever is due now; returns the seconds until the next slot."""
        now = self.clock()
        self.heartbeat = now
        core = self.core
        while self._commands:
            kind, arg = self._commands.popleft()
            if kind == "stop":
                core.stop(now)
            else:
                try:
                    core.accept(arg[0], now, arg[1])
                except TrajectoryError:
                    pass  # the core queued a REJECTED event with the reason
        if now >= self._next_ctrl:
            if self._last_ctrl is not None:
                self.periods.append(now - self._last_ctrl)
            self._last_ctrl = now
            core.control_step(now)
            self._next_ctrl = max(self._next_ctrl + self._ctrl_dt, now)
        elif now >= self._next_fb:
            t0 = time.perf_counter()
            core.feedback_step(now)
            self.read_times.append(time.perf_counter() - t0)
            self._next_fb = now if core.reread_pending else max(self._next_fb + self._fb_dt, now)
        if self.on_state is not None and now >= self._next_state:
            self.on_state(core.joint_state())
            self._next_state = max(self._next_state + 1.0 / self.feedback_rate, now)
        if self.on_status is not None:
            for ev in core.drain_events():
                self.on_status(ev)
        return min(self._next_ctrl, self._next_fb) - self.clock()

    def run_supervised(self, stop: threading.Event, on_crash: Callable[[BaseException], None] | None = None,
                       backoff_s: float = 0.1, max_backoff_s: float = 2.0) -> None:
        """`run` until `stop`; an unexpected exception (a bug, a malformed reply the bus did not catch, a
        failing callback) puts the core in its safe state with the reason, goes to `on_crash`, and the
        loop runs again after a backoff (doubling up to `max_backoff_s`, reset after 10 s without one)."""
        wait = backoff_s
        while not stop.is_set():
            try:
                self.run(stop)
                return
            except Exception as exc:  # noqa: BLE001 - the loop must survive anything; the reason is kept
                now = self.clock()
                wait = backoff_s if now - self.last_crash_at > 10.0 else min(2 * wait, max_backoff_s)
                self.crashes += 1
                self.last_crash_at = now
                self.last_crash = f"{type(exc).__name__}: {exc}"
                try:
                    self.core.enter_safe(f"bus thread error ({self.last_crash}); restarted")
                except Exception:  # noqa: BLE001 - the safe state itself failed (the port): recovery retries it
                    pass
                if on_crash is not None:
                    try:
                        on_crash(exc)
                    except Exception:  # noqa: BLE001 - reporting must not end the loop either
                        pass
                stop.wait(wait)
                self._next_ctrl = self._next_fb = self._next_state = self.clock()

    def run(self, stop: threading.Event, until: Callable[[], bool] | None = None,
            timeout_s: float | None = None) -> None:
        """Loop until `stop` is set, `until()` is true (checked after each step) or timeout_s passes."""
        end = None if timeout_s is None else self.clock() + timeout_s
        while not stop.is_set():
            wait = self.step()
            if until is not None and until():
                return
            if end is not None and self.clock() >= end:
                return
            if wait > 0:
                self._wake.wait(wait)
                self._wake.clear()
