"""Servo health: what each error bit means for the robot, communication errors in a time window,
and the bus-budget check. ROS-agnostic.

Error bits of an AX-12A status packet, and the driver's decision (README, driver section):

| bit | name | decision | why |
|---|---|---|---|
| 32 | overload | safe state | the servo cannot hold its load; alarm shutdown drops its torque |
| 4 | overheating | safe state | above the temperature limit; alarm shutdown drops its torque |
| 2 | angle_limit | safe state | the servo refuses goals: its CW/CCW limits and the joint limits disagree |
| 1 | input_voltage | warning | supply outside the servo's voltage limits; motion continues |
| 8 | range | warning | an instruction out of range (a driver bug, counted as a communication error) |
| 16 | checksum | warning | the servo received a corrupted instruction (counted as a communication error) |
| 64 | instruction | warning | undefined instruction (counted as a communication error) |

Any bit that is also in the servo's Alarm Shutdown mask (read at start-up) is a
safe-state fault too: the servo has dropped its torque.
"""

from __future__ import annotations

import os
from collections import deque
from dataclasses import dataclass, field

from . import ax12
from .bus import ServoStatus, read_bytes, sync_write_bytes

SAFE_FAULTS = frozenset({"overload", "overheating", "angle_limit"})
WARN_FAULTS = frozenset({"input_voltage", "range", "checksum", "instruction"})
COMM_FAULTS = frozenset({"range", "checksum", "instruction"})


def safe_faults(error_bits: int, shutdown_mask: int = 0) -> list[str]:
    """The faults among `error_bits` that put the driver in its safe state."""
    return [n for b, n in ax12.ERROR_BITS.items() if error_bits & b and (n in SAFE_FAULTS or shutdown_mask & b)]


@dataclass
class ServoHealth:
    """One servo as diagnostics see it. Times are monotonic seconds."""

    name: str
    servo_id: int
    status: ServoStatus | None = None
    consecutive_errors: int = 0
    failing_since: float | None = None  # monotonic s of the first failed read in a row (None: answering)
    faults: list[str] = field(default_factory=list)
    missing: bool = False
    recoveries: int = 0
    message: str = ""
    shutdown_mask: int = 0
    comm_error_times: deque = field(default_factory=lambda: deque(maxlen=1000))
    comm_errors_total: int = 0

    def comm_error(self, now: float) -> None:
        self.comm_error_times.append(now)
        self.comm_errors_total += 1

    def comm_errors_in(self, now: float, window_s: float) -> int:
        """Communication errors in the last `window_s` seconds."""
        return sum(1 for t in self.comm_error_times if now - t <= window_s)

    def level(self, now: float, window_s: float) -> tuple[int, str]:
        """(0 OK | 1 WARN | 2 ERROR, message) as diagnostic_msgs levels."""
        if self.missing:
            return 2, f"not answering: {self.message}"
        bad = safe_faults(self.status.error_bits if self.status else 0, self.shutdown_mask)
        if bad:
            return 2, "faults: " + ", ".join(bad)
        if self.faults:
            return 1, "warnings: " + ", ".join(self.faults)
        n = self.comm_errors_in(now, window_s)
        if n:
            return 1, f"{n} communication errors in the last {window_s:g} s"
        return 0, "ok"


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
