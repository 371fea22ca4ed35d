"""Bus layer: the same small interface over dynamixel-sdk (Protocol 1.0) and in memory.

Every call is made from one owner thread (the port is not thread-safe). Reads
are one per servo (AX servos answer neither sync nor bulk reads); goal
position and moving speed go out in one sync-write packet. Failed transfers
are retried a bounded number of times, then raised as BusError; error bits of
a status packet are decoded into named faults and returned with the data.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from . import ax12
from .servo_model import ServoModel


class BusError(IOError):
    """A transfer that failed after its retries (no reply, corrupt reply, port error)."""

    def __init__(self, servo_id: int | None, what: str):
        super().__init__(f"servo {servo_id}: {what}" if servo_id is not None else what)
        self.servo_id = servo_id
        self.what = what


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


@dataclass
class BusStats:
    """Counters for diagnostics and the bus-budget check."""

    reads: int = 0
    writes: int = 0
    sync_writes: int = 0
    bytes_out: int = 0
    bytes_in: int = 0
    retries: int = 0
    comm_errors: dict[int, int] = field(default_factory=dict)
    read_time_s: float = 0.0

    def error(self, servo_id: int) -> None:
        self.comm_errors[servo_id] = self.comm_errors.get(servo_id, 0) + 1


def sync_write_bytes(n_servos: int, data_len: int) -> int:
    """Wire size of a Protocol 1.0 sync write: header, id, len, inst, addr, L, N (id + data), checksum."""
    return 8 + n_servos * (1 + data_len)


def read_bytes(data_len: int) -> int:
    """Wire size of a read: 8-byte instruction plus (6 + data) status."""
    return 8 + 6 + data_len


class Bus:
    """Interface shared by DynamixelBus and MockBus (ticks and raw register values)."""

    stats: BusStats

    def open(self) -> None: ...

    def close(self) -> None: ...

    def ping(self, servo_id: int) -> int:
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


class DynamixelBus(Bus):
    """dynamixel-sdk PortHandler + PacketHandler(1.0) + GroupSyncWrite."""

    def __init__(self, port: str = "/dev/ttyUSB0", baudrate: int = 1_000_000, retries: int = 2,
                 latency_timer_ms: float | None = None):
        import dynamixel_sdk as sdk
        import dynamixel_sdk.port_handler as ph

        self._sdk = sdk
        if latency_timer_ms is not None:
            # the SDK's reply timeout is 2 x LATENCY_TIMER + 2 ms (a busy wait): match the adapter
            ph.LATENCY_TIMER = float(latency_timer_ms)
        self.port_name = port
        self.baudrate = int(baudrate)
        self.retries = int(retries)
        self.port = sdk.PortHandler(port)
        self.packet = sdk.PacketHandler(1.0)
        self.stats = BusStats()
        self._sync = None

    def open(self) -> None:
        try:
            ok = self.port.openPort()
        except Exception as exc:  # noqa: BLE001 - pyserial raises several types
            raise BusError(None, f"cannot open {self.port_name}: {exc}") from exc
        if not ok:
            raise BusError(None, f"cannot open {self.port_name}")
        if not self.port.setBaudRate(self.baudrate):
            self.port.closePort()
            raise BusError(None, f"baud rate {self.baudrate} not supported by the SDK")
        self._sync = self._sdk.GroupSyncWrite(self.port, self.packet, ax12.GOAL_POSITION[0], 4)

    def close(self) -> None:
        if self.port.is_open:
            self.port.closePort()

    def _result(self, servo_id: int, result: int) -> str:
        return self.packet.getTxRxResult(result)

    def _transfer(self, servo_id: int, fn, what: str):
        last = ""
        for attempt in range(self.retries + 1):
            out = fn()
            result = out[1]  # every call returns (data, result, error)
            if result == self._sdk.COMM_SUCCESS:
                return out
            last = self._result(servo_id, result)
            self.stats.error(servo_id)
            if attempt < self.retries:
                self.stats.retries += 1
            # a late reply to this attempt must not answer the next transfer: let it arrive, drop it
            time.sleep(0.002)
            if self.port.is_open:
                self.port.clearPort()
        raise BusError(servo_id, f"{what}: {last}")

    def ping(self, servo_id: int) -> int:
        def call():
            model, result, error = self.packet.ping(self.port, servo_id)
            return (model, error), result, error

        (model, _), _, _ = self._transfer(servo_id, call, "ping")
        self.stats.reads += 2
        self.stats.bytes_out += 6 + 8
        self.stats.bytes_in += 6 + 8
        return int(model)

    def read(self, servo_id: int, reg: tuple[int, int]) -> tuple[int, int]:
        addr, size = reg
        fn = self.packet.read1ByteTxRx if size == 1 else self.packet.read2ByteTxRx
        value, _, error = self._transfer(servo_id, lambda: fn(self.port, servo_id, addr), f"read {addr}")
        self.stats.reads += 1
        self.stats.bytes_out += 8
        self.stats.bytes_in += 6 + size
        return int(value), int(error)

    def write(self, servo_id: int, reg: tuple[int, int], value: int) -> int:
        addr, size = reg
        fn = self.packet.write1ByteTxRx if size == 1 else self.packet.write2ByteTxRx

        def call():
            result, error = fn(self.port, servo_id, addr, int(value))
            return None, result, error

        _, _, error = self._transfer(servo_id, call, f"write {addr}")
        self.stats.writes += 1
        self.stats.bytes_out += 7 + size
        self.stats.bytes_in += 6
        return int(error)

    def read_status(self, servo_id: int) -> ServoStatus:
        addr, size = ax12.STATUS_BLOCK
        t0 = time.perf_counter()
        data, _, error = self._transfer(
            servo_id, lambda: self.packet.readTxRx(self.port, servo_id, addr, size), "status read")
        self.stats.read_time_s += time.perf_counter() - t0
        self.stats.reads += 1
        self.stats.bytes_out += 8
        self.stats.bytes_in += 6 + size
        d = list(data)
        return ServoStatus(servo_id, d[0] | d[1] << 8, d[2] | d[3] << 8, d[4] | d[5] << 8, d[6], d[7], int(error),
                           time.monotonic())

    def sync_write_goals(self, goals: dict[int, tuple[int, int]]) -> None:
        if not goals:
            return
        sync = self._sync
        sync.clearParam()
        for sid, (pos, speed) in goals.items():
            data = [pos & 0xFF, pos >> 8 & 0xFF, speed & 0xFF, speed >> 8 & 0xFF]
            if not sync.addParam(sid, data):
                raise BusError(sid, "sync write parameter rejected")
        result = sync.txPacket()
        sync.clearParam()
        if result != self._sdk.COMM_SUCCESS:
            raise BusError(None, f"sync write: {self.packet.getTxRxResult(result)}")
        self.stats.sync_writes += 1
        self.stats.bytes_out += sync_write_bytes(len(goals), 4)


class MockBus(Bus):
    """In-memory AX-12A chain (the emulator's servo model without a pty): records every write.

    `missing` holds ids that do not answer; `error_bits` per id are reported in every status.
    """

    def __init__(self, ids: list[int], present: dict[int, int] | None = None):
        self.servos = {sid: ServoModel(sid, position=float((present or {}).get(sid, ax12.CENTRE))) for sid in ids}
        self.tables = {sid: s.table for sid, s in self.servos.items()}
        self.writes: list[tuple[str, int, int, int]] = []  # (kind, id, address, value)
        self.missing: set[int] = set()
        self.error_bits: dict[int, int] = {}
        self.stats = BusStats()
        self._t = time.monotonic()

    def _advance(self) -> None:
        now = time.monotonic()
        dt, self._t = now - self._t, now
        for s in self.servos.values():
            s.step(dt)

    def _servo(self, sid: int, what: str) -> ServoModel:
        self._advance()
        if sid not in self.servos or sid in self.missing:
            self.stats.error(sid)
            raise BusError(sid, f"{what}: [TxRxResult] There is no status packet!")
        s = self.servos[sid]
        s.error_bits = self.error_bits.get(sid, 0)
        return s

    def ping(self, servo_id: int) -> int:
        return self._servo(servo_id, "ping").get(ax12.MODEL_NUMBER)

    def read(self, servo_id: int, reg: tuple[int, int]) -> tuple[int, int]:
        s = self._servo(servo_id, f"read {reg[0]}")
        self.stats.reads += 1
        return s.get(reg), s.status_error()

    def write(self, servo_id: int, reg: tuple[int, int], value: int) -> int:
        s = self._servo(servo_id, f"write {reg[0]}")
        data = bytearray(reg[1])
        ax12.put_reg(data, (0, reg[1]), int(value))
        err = s.apply_write(reg[0], bytes(data))
        self.writes.append(("write", servo_id, reg[0], int(value)))
        self.stats.writes += 1
        return s.status_error() | err

    def read_status(self, servo_id: int) -> ServoStatus:
        s = self._servo(servo_id, "status read")
        self.stats.reads += 1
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
        self.stats.sync_writes += 1
        self.stats.bytes_out += sync_write_bytes(len(goals), 4)
