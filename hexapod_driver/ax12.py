"""Dynamixel AX-12A: control table, Protocol 1.0 constants, unit conversions, calibration.

Position: 0..1023 ticks over 300 degrees, 512 at the centre (0.2933 deg/tick).
Moving speed: about 0.111 rpm per unit, 0 = maximum speed. Present speed and
load: bits 0-9 magnitude, bit 10 direction (set = clockwise). Voltage in 0.1 V.
Joint angles are radians in the joint frame (the robot YAML's convention);
servo angle = direction * joint angle + zero offset.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

MODEL_NUMBER_AX12A = 12

# control table: (address, size in bytes)
MODEL_NUMBER = (0, 2)
ID = (3, 1)
BAUD_RATE = (4, 1)
RETURN_DELAY_TIME = (5, 1)  # units of 2 us
CW_ANGLE_LIMIT = (6, 2)
CCW_ANGLE_LIMIT = (8, 2)
TEMPERATURE_LIMIT = (11, 1)
MIN_VOLTAGE_LIMIT = (12, 1)
MAX_VOLTAGE_LIMIT = (13, 1)
MAX_TORQUE = (14, 2)
STATUS_RETURN_LEVEL = (16, 1)
ALARM_LED = (17, 1)
ALARM_SHUTDOWN = (18, 1)
TORQUE_ENABLE = (24, 1)
GOAL_POSITION = (30, 2)
MOVING_SPEED = (32, 2)
TORQUE_LIMIT = (34, 2)
PRESENT_POSITION = (36, 2)
PRESENT_SPEED = (38, 2)
PRESENT_LOAD = (40, 2)
PRESENT_VOLTAGE = (42, 1)
PRESENT_TEMPERATURE = (43, 1)
MOVING = (46, 1)
CONTROL_TABLE_SIZE = 50

STATUS_BLOCK = (36, 8)  # position, speed, load, voltage, temperature in one read

# Protocol 1.0
BROADCAST_ID = 0xFE
INST_PING, INST_READ, INST_WRITE, INST_REG_WRITE, INST_ACTION, INST_RESET = 1, 2, 3, 4, 5, 6
INST_SYNC_WRITE = 0x83

ERROR_BITS = {
    1: "input_voltage",
    2: "angle_limit",
    4: "overheating",
    8: "range",
    16: "checksum",
    32: "overload",
    64: "instruction",
}

TICKS = 1023
RANGE_DEG = 300.0
CENTRE = 512
DEG_PER_TICK = RANGE_DEG / TICKS
RPM_PER_SPEED_UNIT = 0.111


def get_reg(table: bytearray, reg: tuple[int, int]) -> int:
    """Little-endian register value from a control table."""
    addr, size = reg
    return table[addr] if size == 1 else table[addr] | table[addr + 1] << 8


def put_reg(table: bytearray, reg: tuple[int, int], value: int) -> None:
    addr, size = reg
    table[addr] = value & 0xFF
    if size == 2:
        table[addr + 1] = value >> 8 & 0xFF


def decode_errors(bits: int) -> list[str]:
    """Names of the error bits set in a status packet's error byte."""
    return [name for bit, name in ERROR_BITS.items() if bits & bit]


def deg_to_ticks(deg: float) -> int:
    """Servo angle (deg, 0 at the centre) to goal-position ticks (rounded, not clamped)."""
    return int(round(CENTRE + deg / DEG_PER_TICK))


def ticks_to_deg(ticks: float) -> float:
    return (ticks - CENTRE) * DEG_PER_TICK


def speed_units_from_rad_s(rad_s: float) -> int:
    """Moving Speed register value for a joint speed (rad/s); 0 means 'maximum' on the servo."""
    rpm = abs(rad_s) * 60.0 / (2 * math.pi)
    return max(1, min(1023, int(round(rpm / RPM_PER_SPEED_UNIT))))


def signed_10bit(raw: int) -> int:
    """Present speed / load: bit 10 is the direction (set = clockwise, negative here)."""
    mag = raw & 0x3FF
    return -mag if raw & 0x400 else mag


def speed_rad_s(raw: int) -> float:
    return signed_10bit(raw) * RPM_PER_SPEED_UNIT * 2 * math.pi / 60.0


def load_fraction(raw: int) -> float:
    """Present load as a fraction of maximum torque, counter-clockwise positive."""
    return signed_10bit(raw) / 1023.0


def voltage_v(raw: int) -> float:
    return raw / 10.0


class JointLimitError(ValueError):
    """A set-point outside a joint's limits; nothing is sent."""


@dataclass(frozen=True)
class JointCalibration:
    """One joint's servo mapping and limits (joint frame in rad; limits in deg as in the YAML)."""

    name: str
    servo_id: int
    zero_offset_deg: float = 0.0
    direction: int = 1
    min_deg: float = -150.0
    max_deg: float = 150.0

    def __post_init__(self):
        if self.direction not in (1, -1):
            raise ValueError(f"{self.name}: direction must be 1 or -1")
        if not self.min_deg < self.max_deg:
            raise ValueError(f"{self.name}: min_deg must be below max_deg")
        lo, hi = sorted(self.servo_deg(math.radians(v)) for v in (self.min_deg, self.max_deg))
        if lo < -RANGE_DEG / 2 - 1e-9 or hi > RANGE_DEG / 2 + 1e-9:
            raise ValueError(f"{self.name}: joint limits map outside the servo's 300 degree range")

    def within(self, angle_rad: float) -> bool:
        deg = math.degrees(angle_rad)
        return self.min_deg - 1e-9 <= deg <= self.max_deg + 1e-9

    def servo_deg(self, angle_rad: float) -> float:
        return self.direction * math.degrees(angle_rad) + self.zero_offset_deg

    def to_ticks(self, angle_rad: float) -> int:
        """Goal position for a joint angle; raises JointLimitError outside the joint limits."""
        if not math.isfinite(angle_rad) or not self.within(angle_rad):
            raise JointLimitError(f"{self.name}: {math.degrees(angle_rad):.2f} deg outside "
                                  f"[{self.min_deg}, {self.max_deg}]")
        return min(TICKS, max(0, deg_to_ticks(self.servo_deg(angle_rad))))

    def from_ticks(self, ticks: float) -> float:
        """Joint angle (rad) for a present position."""
        return math.radians((ticks_to_deg(ticks) - self.zero_offset_deg) * self.direction)

    def tick_limits(self) -> tuple[int, int]:
        """(CW, CCW) servo limits in ticks that the joint limits need."""
        a, b = (deg_to_ticks(self.servo_deg(math.radians(v))) for v in (self.min_deg, self.max_deg))
        return min(a, b), max(a, b)
