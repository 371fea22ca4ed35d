"""Bus layer: the same small interface over dynamixel-sdk (Protocol 1.0) and in memory.

Every call is made from one owner thread (the port is not thread-safe). Reads
are one per servo (AX servos answer neither sync nor bulk reads); goal
position and moving speed go out in one sync-write packet. Failed transfers
are retried a bounded number of times, then raised as BusError; any exception
of the port itself (pyserial's SerialException, termios.error, OSError: the
adapter is gone) is raised as PortError. Error bits of a status packet are
decoded into named faults and returned with the data.

The wait for a reply is bounded per port instance (`set_reply_wait_ms`), never
through the SDK's process-wide LATENCY_TIMER.
"""

from __future__ import annotations

import select
import termios
import time
from dataclasses import dataclass
from typing import Any

import serial

from . import ax12
from .servo_model import ServoModel


class BusError(IOError):
    """A transfer that failed after its retries (no reply, corrupt reply, port error)."""

    def __init__(self, servo_id: int | None, what: str):
        super().__init__(f"servo {servo_id}: {what}" if servo_id is not None else what)
        self.servo_id = servo_id
        self.what = what


class PortError(BusError):
    """The port itself failed (adapter unplugged, device gone): every servo is unreachable."""

    def __init__(self, what: str):
        super().__init__(None, what)


@dataclass
class ServoStatus:
    """One 8-byte read from Present Position: raw values and decoded faults."""

    servo_id: int
    position: int  # ticks
    speed_raw: int
    load_raw: int
    voltage_raw: int
    temperature_c: int
    error_bits: int
    stamp: float = 0.0

    @property
    def faults(self) -> list[str]:
        return ax12.decode_errors(self.error_bits)


def sync_write_bytes(n_servos: int, data_len: int) -> int:
    """Wire size of a Protocol 1.0 sync write: header, id, len, inst, addr, L, N (id + data), checksum."""
    return 8 + n_servos * (1 + data_len)


def read_bytes(data_len: int) -> int:
    """Wire size of a read: 8-byte instruction plus (6 + data) status."""
    return 8 + 6 + data_len


def parse_status(servo_id: int, data: bytes, error_bits: int, stamp: float = 0.0) -> ServoStatus:
    """The 8 data bytes of a status read (Present Position .. Present Temperature) as a ServoStatus;
    any other length is a BusError (a malformed reply), never an IndexError."""
    n = ax12.STATUS_BLOCK[1]
    if len(data) != n:
        raise BusError(servo_id, f"status read: reply with {len(data)} data bytes, expected {n}")
    d = data
    return ServoStatus(servo_id, d[0] | d[1] << 8, d[2] | d[3] << 8, d[4] | d[5] << 8, d[6], d[7], int(error_bits),
                       stamp)


class Bus:
    """Interface shared by DynamixelBus and MockBus (ticks and raw register values)."""

    def open(self) -> None: ...

    def close(self) -> None: ...

    def set_reply_wait_ms(self, ms: float) -> None:
        """Bound the wait for one reply (beyond its own transmission time)."""

    def ping(self, servo_id: int, retries: int | None = None) -> int:
        """Model number; raises BusError when the servo does not answer."""
        raise NotImplementedError

    def read(self, servo_id: int, reg: tuple[int, int]) -> tuple[int, int]:
        """(value, error bits) of one register."""
        raise NotImplementedError

    def write(self, servo_id: int, reg: tuple[int, int], value: int) -> int:
        """Write one register; returns the status error bits."""
        raise NotImplementedError

    def read_status(self, servo_id: int) -> ServoStatus:
        raise NotImplementedError

    def sync_write_goals(self, goals: dict[int, tuple[int, int]]) -> None:
        """Goal position and moving speed {id: (ticks, speed units)} in one packet (no reply)."""
        raise NotImplementedError


def _bounded_port_handler(sdk, port: str, reply_wait_ms: float):
    """A PortHandler whose reply timeout is this instance's `reply_wait_ms`, not 2 x LATENCY_TIMER + 2 ms."""

    class BoundedPortHandler(sdk.PortHandler):
        def setPacketTimeout(self, packet_length):  # noqa: N802 - the SDK's name
            self.packet_start_time = self.getCurrentTime()
            self.packet_timeout = self.tx_time_per_byte * packet_length + self.reply_wait_ms

        def readPort(self, length):  # noqa: N802 - the SDK's name
            """As the SDK's, but sleep in select (at most 1 ms, never past the timeout) instead of spinning."""
            data = self.ser.read(length)
            if not data:
                left_ms = self.packet_timeout - self.getTimeSinceStart()
                if left_ms > 0:
                    select.select([self.ser.fileno()], [], [], min(left_ms, 1.0) / 1e3)
                    data = self.ser.read(length)
            return data

    ph = BoundedPortHandler(port)
    ph.reply_wait_ms = float(reply_wait_ms)
    return ph


class DynamixelBus(Bus):
    """dynamixel-sdk PortHandler + PacketHandler(1.0) + GroupSyncWrite.

    `latency_timer_ms` (the USB adapter's, default the SDK's 16) sets the first
    reply wait, 2 x latency + 2 ms as in the SDK; `set_reply_wait_ms` tightens it
    once the reply time is measured. Status reads get `status_retries` retries
    (the driver re-reads a servo that missed at once), everything else `retries`.
    """

    def __init__(self, port: str = "/dev/ttyUSB0", baudrate: int = 1_000_000, retries: int = 2,
                 latency_timer_ms: float | None = None, status_retries: int = 0):
        import dynamixel_sdk as sdk

        self._sdk = sdk
        latency = 16.0 if latency_timer_ms is None else float(latency_timer_ms)
        self.port_name = port
        self.baudrate = int(baudrate)
        self.retries = int(retries)
        self.status_retries = int(status_retries)
        self.port = _bounded_port_handler(sdk, port, 2.0 * latency + 2.0)
        self.packet = sdk.PacketHandler(1.0)
        self._sync: Any = None  # the SDK's GroupSyncWrite once open
        self.malformed_replies = 0  # replies with a valid checksum but another id or data length

    @property
    def reply_wait_ms(self) -> float:
        return self.port.reply_wait_ms

    def set_reply_wait_ms(self, ms: float) -> None:
        self.port.reply_wait_ms = float(ms)

    def open(self) -> None:
        try:
            ok = self.port.openPort()
        except Exception as exc:  # noqa: BLE001 - pyserial raises several types
            raise PortError(f"cannot open {self.port_name}: {exc}") from exc
        if not ok:
            raise PortError(f"cannot open {self.port_name}")
        self._sync = self._sdk.GroupSyncWrite(self.port, self.packet, ax12.GOAL_POSITION[0], 4)

    def close(self) -> None:
        try:
            if self.port.is_open:
                self.port.closePort()
        except Exception:  # noqa: BLE001 - closing a vanished device may fail; it is closed either way
            self.port.is_open = False

    def _call(self, fn):
        """Run one SDK call; an exception of the port becomes PortError, any other (the SDK indexing a
        malformed reply) a failed transfer: (None, COMM_RX_CORRUPT, 0)."""
        if not self.port.is_open:
            raise PortError(f"{self.port_name} is not open")
        try:
            return fn()
        except (OSError, termios.error, serial.SerialException) as exc:
            self.port.is_using = False
            raise PortError(f"{self.port_name}: {type(exc).__name__}: {exc}") from exc
        except (IndexError, TypeError, ValueError):
            self.port.is_using = False
            return None, self._sdk.COMM_RX_CORRUPT, 0

    def _transfer(self, servo_id: int, fn, what: str, retries: int | None = None):
        last = ""
        tries = self.retries if retries is None else retries
        for _ in range(tries + 1):
            out = self._call(fn)
            result = out[1]  # every call returns (data, result, error)
            if result == self._sdk.COMM_SUCCESS:
                return out
            last = self.packet.getTxRxResult(result)
            # a late reply to this attempt must not answer the next transfer: drop what has arrived
            self._call(self.port.clearPort)
        raise BusError(servo_id, f"{what}: {last}")

    def ping(self, servo_id: int, retries: int | None = None) -> int:
        def call():
            model, result, error = self.packet.ping(self.port, servo_id)
            return (model, error), result, error

        (model, _), _, _ = self._transfer(servo_id, call, "ping", retries)
        return int(model)

    def read(self, servo_id: int, reg: tuple[int, int]) -> tuple[int, int]:
        addr, size = reg
        data, _, error = self._transfer(servo_id, lambda: self._read_block(servo_id, addr, size), f"read {addr}")
        return int(data[0] if size == 1 else data[0] | data[1] << 8), int(error)

    def write(self, servo_id: int, reg: tuple[int, int], value: int) -> int:
        addr, size = reg
        fn = self.packet.write1ByteTxRx if size == 1 else self.packet.write2ByteTxRx

        def call():
            result, error = fn(self.port, servo_id, addr, int(value))
            return None, result, error

        _, _, error = self._transfer(servo_id, call, f"write {addr}")
        return int(error)

    def _read_block(self, servo_id: int, addr: int, size: int):
        """The SDK's readTxRx through its txRxPacket, checking the reply as readTxRx does not: a packet of
        another servo, or whose length byte is not `size` data bytes (a valid packet, too short or too long),
        is a corrupt reply. Returns (data, result, error) with exactly `size` data bytes on success."""
        sdk = self._sdk
        tx = [0] * 8
        tx[sdk.protocol1_packet_handler.PKT_ID] = servo_id
        tx[sdk.protocol1_packet_handler.PKT_LENGTH] = 4
        tx[sdk.protocol1_packet_handler.PKT_INSTRUCTION] = sdk.INST_READ
        tx[sdk.protocol1_packet_handler.PKT_PARAMETER0] = addr
        tx[sdk.protocol1_packet_handler.PKT_PARAMETER0 + 1] = size
        rx, result, error = self.packet.txRxPacket(self.port, tx)
        if result != sdk.COMM_SUCCESS:
            return [], result, 0
        if len(rx) != size + 6 or rx[2] != servo_id or rx[3] != size + 2:
            self.malformed_replies += 1
            return [], sdk.COMM_RX_CORRUPT, 0
        return rx[5:5 + size], result, rx[4]

    def read_status(self, servo_id: int) -> ServoStatus:
        addr, size = ax12.STATUS_BLOCK
        data, _, error = self._transfer(
            servo_id, lambda: self._read_block(servo_id, addr, size), "status read", self.status_retries)
        return parse_status(servo_id, bytes(data), int(error), time.monotonic())

    def sync_write_goals(self, goals: dict[int, tuple[int, int]]) -> None:
        if not goals:
            return
        sync = self._sync
        sync.clearParam()
        for sid, (pos, speed) in goals.items():
            data = [pos & 0xFF, pos >> 8 & 0xFF, speed & 0xFF, speed >> 8 & 0xFF]
            if not sync.addParam(sid, data):
                raise BusError(sid, "sync write parameter rejected")
        result = self._call(sync.txPacket)
        sync.clearParam()
        if result != self._sdk.COMM_SUCCESS:
            raise BusError(None, f"sync write: {self.packet.getTxRxResult(result)}")


class MockBus(Bus):
    """In-memory AX-12A chain (the emulator's servo model without a pty): records every write.

    `missing` holds ids that do not answer; `error_bits` per id are reported in
    every status; `port_gone` makes every call raise PortError (adapter unplugged).
    """

    def __init__(self, ids: list[int], present: dict[int, int] | None = None):
        self.servos = {sid: ServoModel(sid, position=float((present or {}).get(sid, ax12.CENTRE))) for sid in ids}
        self.tables = {sid: s.table for sid, s in self.servos.items()}
        self.writes: list[tuple[str, int, int, int]] = []  # (kind, id, address, value)
        self.missing: set[int] = set()
        self.error_bits: dict[int, int] = {}
        self.port_gone = False
        self.is_open = False
        self._t = time.monotonic()

    def open(self) -> None:
        if self.port_gone:
            raise PortError("cannot open the mock port: gone")
        self.is_open = True

    def close(self) -> None:
        self.is_open = False

    def _advance(self) -> None:
        if self.port_gone or not self.is_open:
            self.is_open = False
            raise PortError("mock port gone")
        now = time.monotonic()
        dt, self._t = now - self._t, now
        for s in self.servos.values():
            s.step(dt)

    def _servo(self, sid: int, what: str) -> ServoModel:
        self._advance()
        if sid not in self.servos or sid in self.missing:
            raise BusError(sid, f"{what}: [TxRxResult] There is no status packet!")
        s = self.servos[sid]
        s.error_bits = self.error_bits.get(sid, 0)
        return s

    def ping(self, servo_id: int, retries: int | None = None) -> int:
        return self._servo(servo_id, "ping").get(ax12.MODEL_NUMBER)

    def read(self, servo_id: int, reg: tuple[int, int]) -> tuple[int, int]:
        s = self._servo(servo_id, f"read {reg[0]}")
        return s.get(reg), s.status_error()

    def write(self, servo_id: int, reg: tuple[int, int], value: int) -> int:
        s = self._servo(servo_id, f"write {reg[0]}")
        data = bytearray(reg[1])
        ax12.put_reg(data, (0, reg[1]), int(value))
        err = s.apply_write(reg[0], bytes(data))
        self.writes.append(("write", servo_id, reg[0], int(value)))
        return s.status_error() | err

    def read_status(self, servo_id: int) -> ServoStatus:
        s = self._servo(servo_id, "status read")
        return ServoStatus(servo_id, s.get(ax12.PRESENT_POSITION), s.get(ax12.PRESENT_SPEED),
                           s.get(ax12.PRESENT_LOAD), s.get(ax12.PRESENT_VOLTAGE), s.get(ax12.PRESENT_TEMPERATURE),
                           s.status_error(), time.monotonic())

    def sync_write_goals(self, goals: dict[int, tuple[int, int]]) -> None:
        self._advance()
        for sid, (pos, speed) in goals.items():
            if sid in self.servos and sid not in self.missing:  # a sync write gets no reply either way
                self.servos[sid].apply_write(ax12.GOAL_POSITION[0], bytes([pos & 0xFF, pos >> 8, speed & 0xFF,
                                                                           speed >> 8]))
            self.writes.append(("sync", sid, ax12.GOAL_POSITION[0], pos))
