"""The bus side of the driver core: start-up, feedback reads, fault handling, recovery, read timing.

`ServoIO` is a mixin of `driver.DriverCore`, which owns the state declared below (see its constructor)
and `enter_safe`. Everything here runs in the bus thread under `lock`, like the rest of the core.
Units: joint angles in rad (joint frame), times in monotonic s.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable

import numpy as np

from . import ax12
from .ax12 import JointCalibration
from .bus import Bus, BusError, PortError
from .health import COMM_FAULTS, ServoHealth, safe_faults
from .motion import CommandLimiter


class ServoIO:
    """Start-up, feedback, faults and recovery on the bus (a mixin: DriverCore holds the state)."""

    bus: Bus
    lock: threading.RLock
    log: Callable[[str], None]
    order: list[str]
    index: dict[str, int]
    cal: dict[str, JointCalibration]
    health: dict[str, ServoHealth]
    limiter: CommandLimiter
    lo: np.ndarray
    hi: np.ndarray
    hold: np.ndarray
    _prev_ref: np.ndarray | None
    return_delay_us: float | None
    write_angle_limits: bool
    missing_timeout_s: float
    recovery_period_s: float
    safe: bool
    safe_reason: str
    port_ok: bool
    started: bool
    tracking_error_rad: float
    _rr: int
    _reread: str | None
    _last_recovery: float

    def enter_safe(self, reason: str) -> None:
        """DriverCore.enter_safe: end what runs, apply the safe policy."""
        raise NotImplementedError

    # ----------------------------------------------------------------- start-up
    def startup(self) -> list[str]:
        """Ping all servos, configure, check limits, read the pose, torque on. Returns warnings."""
        with self.lock:
            try:
                return self._startup()
            except PortError as exc:
                self._port_lost(exc)
                return [str(exc)]

    def _startup(self) -> list[str]:
        warnings, missing = [], []
        for name in self.order:
            h = self.health[name]
            try:
                model = self.bus.ping(h.servo_id, retries=4)  # not time-critical: be patient
                h.missing = False
                if model != ax12.MODEL_NUMBER_AX12A:
                    warnings.append(f"{name} (id {h.servo_id}): model number {model}, expected 12 (AX-12A)")
            except PortError:
                raise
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
                h.shutdown_mask, _ = self.bus.read(h.servo_id, ax12.ALARM_SHUTDOWN)
                if cw == 0 and ccw == 0:
                    warnings.append(f"{name}: servo is in wheel mode (CW = CCW = 0)")
                elif cw > lo or ccw < hi:
                    warnings.append(f"{name}: servo angle limits [{cw}, {ccw}] ticks are narrower than the joint "
                                    f"limits [{lo}, {hi}]: goals outside them will be refused")
                h.status = self.bus.read_status(h.servo_id)
            except PortError:
                raise
            except BusError as exc:
                h.missing, h.message = True, str(exc)
                self.enter_safe(f"{name}: {exc}")
        self._hold_present()
        self.started = True
        if not self.safe:
            self.set_torque(True)
        return warnings

    def open(self) -> bool:
        """Open the port; on failure the driver starts in the safe state and retries every recovery period."""
        with self.lock:
            try:
                self.bus.open()
                self.port_ok = True
                return True
            except PortError as exc:
                self._port_lost(exc)
                return False

    @property
    def reread_pending(self) -> bool:
        return self._reread is not None

    def tune_reply_wait(self, factor: float = 4.0, floor_ms: float = 5.0) -> tuple[float, float]:
        """Bound the per-read reply wait by the measured read time: max(factor x median, floor) ms, never
        above the wait in force. Returns (median read ms, wait ms); (nan, wait) if nothing answered."""
        times = self.measure_read_ms()
        current = float(getattr(self.bus, "reply_wait_ms", math.inf))
        if not times:
            return float("nan"), current
        med = float(np.median(times))
        wait = min(max(factor * med, floor_ms), current)
        self.bus.set_reply_wait_ms(wait)
        return med, wait

    def _present(self) -> np.ndarray:
        """Present positions (J,) rad; the last command where a servo has not been read."""
        q = self.limiter.q.copy()
        for name in self.order:
            h = self.health[name]
            if h.status is not None:
                q[self.index[name]] = self.cal[name].from_ticks(h.status.position)
        return np.clip(q, self.lo, self.hi)

    def _hold_present(self) -> None:
        self.limiter.reset(self._present())
        self.hold = self.limiter.q.copy()
        self._prev_ref = None

    def set_torque(self, on: bool) -> None:
        for name in self.order:
            h = self.health[name]
            if h.missing:
                continue
            try:
                self.bus.write(h.servo_id, ax12.TORQUE_ENABLE, int(on))
            except PortError:
                raise
            except BusError as exc:
                self._comm_failure(name, exc, time.monotonic())

    # ----------------------------------------------------------------- feedback
    def feedback_step(self, now: float) -> ServoHealth | None:
        """Read one servo (the one that just missed, else the next in round robin); check its faults.

        In the safe state it also attempts recovery every `recovery_period_s` (the first one a period
        after entering it).
        """
        with self.lock:
            was_safe = self.safe
            h = self._feedback(now)
            if self.safe and not was_safe:
                self._last_recovery = now
            else:
                self._maybe_recover(now)
            return h

    def _feedback(self, now: float) -> ServoHealth | None:
        if not self.port_ok:
            return None
        name = self._reread or self.order[self._rr % len(self.order)]
        if self._reread is None:
            self._rr += 1
        self._reread = None
        h = self.health[name]
        if h.missing:
            return h
        try:
            st = self.bus.read_status(h.servo_id)
        except PortError as exc:
            self._port_lost(exc)
            return h
        except BusError as exc:
            self._comm_failure(name, exc, now)
            return h
        h.status, h.consecutive_errors, h.failing_since = st, 0, None
        h.faults = st.faults
        if COMM_FAULTS & set(h.faults):
            h.comm_error(now)
        bad = safe_faults(st.error_bits, h.shutdown_mask)
        if bad:
            self.enter_safe(f"{name} (id {h.servo_id}) reports {', '.join(bad)}")
        self._tracking_error()
        return h

    def _tracking_error(self) -> None:
        err = 0.0
        for name in self.order:
            h = self.health[name]
            if h.status is not None and not h.missing:
                j = self.index[name]
                err = max(err, abs(self.cal[name].from_ticks(h.status.position) - float(self.limiter.q[j])))
        self.tracking_error_rad = err

    def _comm_failure(self, name: str, exc: BusError, now: float) -> None:
        """A failed transfer: the servo is missing once it has failed every read (at least two, the second
        at once) for `missing_timeout_s` since the first failure; else it is read again at once."""
        h = self.health[name]
        h.comm_error(now)
        h.consecutive_errors += 1
        h.message = str(exc)
        if h.failing_since is None:
            h.failing_since = now
        silent_s = now - h.failing_since
        if h.consecutive_errors >= 2 and silent_s >= self.missing_timeout_s - 1e-9:  # (a clock tick: ns)
            if not h.missing:
                h.missing = True
                self.enter_safe(f"{name} (id {h.servo_id}) stopped answering: no reply for {silent_s * 1e3:.0f} ms "
                                f"({h.consecutive_errors} reads; {exc.what})")
        else:
            self._reread = name  # read it again at once: a dead servo is found within a few slots

    def _port_lost(self, exc: PortError) -> None:
        first = self.port_ok
        self.port_ok = False
        for h in self.health.values():
            h.missing, h.message = True, f"port gone: {exc.what}"
        self.bus.close()
        if first:
            self.enter_safe(f"port gone: {exc.what}")

    def _maybe_recover(self, now: float) -> None:
        """In the safe state, every recovery period: reopen a lost port, ping missing servos, restore the
        torque limit that alarm shutdown dropped; leave the safe state when all servos answer without faults."""
        if not self.safe or now - self._last_recovery < self.recovery_period_s:
            return
        self._last_recovery = now
        if not self.port_ok:
            try:
                self.bus.open()
            except PortError as exc:
                self.safe_reason = f"port gone: {exc.what}"
                return
            self.port_ok = True
            self.log("port reopened")
        if not self.started:
            self.safe, self.safe_reason = False, ""
            try:
                for w in self._startup():
                    self.log(w)
            except PortError as exc:
                self._port_lost(exc)
            return
        ok = True
        try:
            for name in self.order:
                h = self.health[name]
                try:
                    if h.missing:
                        self.bus.ping(h.servo_id, retries=0)
                        h.missing, h.consecutive_errors, h.failing_since = False, 0, None
                        h.message = "answering again"
                    st = self.bus.read_status(h.servo_id)
                    h.status, h.faults = st, st.faults
                    if h.shutdown_mask == 0:
                        h.shutdown_mask, _ = self.bus.read(h.servo_id, ax12.ALARM_SHUTDOWN)
                    if safe_faults(st.error_bits, h.shutdown_mask):
                        ok = False
                        continue
                    limit, _ = self.bus.read(h.servo_id, ax12.TORQUE_LIMIT)
                    if limit == 0:  # alarm shutdown dropped it: restore from Max Torque
                        max_torque, _ = self.bus.read(h.servo_id, ax12.MAX_TORQUE)
                        self.bus.write(h.servo_id, ax12.TORQUE_LIMIT, max_torque or 1023)
                        h.recoveries += 1
                        h.message = f"torque limit restored to {max_torque or 1023} after alarm shutdown"
                        self.log(f"{name}: {h.message}")
                except PortError:
                    raise
                except BusError as exc:
                    h.missing, h.message = True, str(exc)
                    ok = False
            if ok:
                self.safe, self.safe_reason = False, ""
                self._hold_present()
                self.set_torque(True)
                self.log("recovered: all servos answer without faults; holding the present pose")
        except PortError as exc:
            self._port_lost(exc)

    # ------------------------------------------------------------- feedback out
    def joint_state(self) -> tuple[list[str], list[float], list[float], list[float]]:
        with self.lock:
            names, pos, vel, eff = [], [], [], []
            for name in self.order:
                h, c = self.health[name], self.cal[name]
                if h.status is None or h.missing:
                    continue
                names.append(name)
                pos.append(c.from_ticks(h.status.position))
                vel.append(c.direction * ax12.speed_rad_s(h.status.speed_raw))
                eff.append(c.direction * ax12.load_fraction(h.status.load_raw))
            return names, pos, vel, eff

    def measure_read_ms(self, samples: int = 8) -> list[float]:
        """Times (ms) of `samples` status reads that succeeded, round robin over the answering servos."""
        with self.lock:
            ids = [h.servo_id for h in self.health.values() if not h.missing]
            out = []
            for k in range(samples if ids else 0):
                t0 = time.perf_counter()
                try:
                    self.bus.read_status(ids[k % len(ids)])
                    out.append((time.perf_counter() - t0) * 1e3)
                except BusError:
                    pass
            return out
