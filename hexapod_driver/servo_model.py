"""State and behaviour of one AX-12A: control table, goal tracking, faults.

Shared by the in-memory MockBus and the pty emulator, so both behave alike:
writes land in the control table (a goal outside the CW/CCW limits is refused
with the angle-limit bit; writing a goal turns torque on), Present Position
moves toward Goal Position at the Moving Speed (no load), and injected error
bits are reported in every status.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from . import ax12


@dataclass
class ServoModel:
    servo_id: int
    table: bytearray = field(default_factory=lambda: bytearray(ax12.CONTROL_TABLE_SIZE))
    position: float = float(ax12.CENTRE)
    registered: tuple[int, bytes] | None = None
    no_reply: bool = False
    corrupt: bool = False
    short_reply: bool = False  # answer reads with half the data asked for (a valid packet, checksum right)
    gone: bool = False
    error_bits: int = 0  # injected (sticky) error bits

    def __post_init__(self):
        t = self.table
        ax12.put_reg(t, ax12.MODEL_NUMBER, ax12.MODEL_NUMBER_AX12A)
        t[2] = 24  # firmware version
        ax12.put_reg(t, ax12.ID, self.servo_id)
        ax12.put_reg(t, ax12.BAUD_RATE, 1)
        ax12.put_reg(t, ax12.RETURN_DELAY_TIME, 250)
        ax12.put_reg(t, ax12.CW_ANGLE_LIMIT, 0)
        ax12.put_reg(t, ax12.CCW_ANGLE_LIMIT, 1023)
        ax12.put_reg(t, ax12.TEMPERATURE_LIMIT, 70)
        ax12.put_reg(t, ax12.MIN_VOLTAGE_LIMIT, 60)
        ax12.put_reg(t, ax12.MAX_VOLTAGE_LIMIT, 140)
        ax12.put_reg(t, ax12.MAX_TORQUE, 1023)
        ax12.put_reg(t, ax12.STATUS_RETURN_LEVEL, 2)
        ax12.put_reg(t, ax12.ALARM_LED, 36)
        ax12.put_reg(t, ax12.ALARM_SHUTDOWN, 36)
        ax12.put_reg(t, ax12.TORQUE_LIMIT, 1023)
        ax12.put_reg(t, ax12.GOAL_POSITION, int(self.position))
        ax12.put_reg(t, ax12.PRESENT_POSITION, int(self.position))
        ax12.put_reg(t, ax12.PRESENT_VOLTAGE, 120)
        ax12.put_reg(t, ax12.PRESENT_TEMPERATURE, 34)

    def get(self, reg: tuple[int, int]) -> int:
        return ax12.get_reg(self.table, reg)

    def set(self, reg: tuple[int, int], value: int) -> None:
        ax12.put_reg(self.table, reg, value)

    def status_error(self) -> int:
        err = self.error_bits
        if err & 4 or self.get(ax12.PRESENT_TEMPERATURE) > self.get(ax12.TEMPERATURE_LIMIT):
            err |= 4
        return err

    def apply_write(self, addr: int, data: bytes) -> int:
        """Write data at addr; returns error bits (range, angle limit)."""
        if addr + len(data) > ax12.CONTROL_TABLE_SIZE or addr < 3:
            return 8  # range error: model number and firmware are read-only
        if addr <= ax12.GOAL_POSITION[0] < addr + len(data) - 1:
            goal = data[ax12.GOAL_POSITION[0] - addr] | data[ax12.GOAL_POSITION[0] - addr + 1] << 8
            cw, ccw = self.get(ax12.CW_ANGLE_LIMIT), self.get(ax12.CCW_ANGLE_LIMIT)
            if not (cw <= goal <= ccw) or goal > 1023:
                return 2  # angle limit: the goal is not taken
        self.table[addr:addr + len(data)] = data
        if addr <= ax12.GOAL_POSITION[0] < addr + len(data):
            self.set(ax12.TORQUE_ENABLE, 1)  # writing a goal turns torque on, as on the servo
        return 0

    def step(self, dt: float) -> None:
        """Track the goal at the moving speed (no load) for dt seconds."""
        if not self.get(ax12.TORQUE_ENABLE) or not self.get(ax12.TORQUE_LIMIT):
            self.set(ax12.PRESENT_SPEED, 0)
            self.set(ax12.MOVING, 0)
            return
        goal = self.get(ax12.GOAL_POSITION)
        speed = self.get(ax12.MOVING_SPEED) or 1023
        rate = speed * ax12.RPM_PER_SPEED_UNIT * 6.0 / ax12.DEG_PER_TICK  # ticks per second
        delta = goal - self.position
        step = math.copysign(min(abs(delta), rate * dt), delta)
        self.position += step
        self.set(ax12.PRESENT_POSITION, int(round(self.position)))
        moving = abs(goal - self.position) > 0.5
        self.set(ax12.MOVING, int(moving))
        self.set(ax12.PRESENT_SPEED, (speed if moving else 0) | (0x400 if moving and delta < 0 else 0))
