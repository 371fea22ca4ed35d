"""An AX-12A chain that speaks Protocol 1.0 on a pseudo-terminal.

The real dynamixel-sdk opens `device` (the pty's slave) like /dev/ttyUSB0.
Each emulated servo has its own control table; the chain answers ping,
read, write, reg write / action, reset and sync write, checks checksums,
honours the status return level and the return delay time, moves Present
Position toward Goal Position at the Moving Speed, and drops the torque limit
on an alarm-shutdown fault. Faults are injected per servo: no reply,
corrupted checksum, error bits (overload, overheating, ...), or gone.
"""

from __future__ import annotations

import os
import select
import threading
import time
import tty

from . import ax12
from .servo_model import ServoModel


class EmulatedBus:
    """A chain of emulated AX-12A servos on a pty; `device` is the path to open."""

    def __init__(self, ids: list[int], present: dict[int, int] | None = None, tick_s: float = 0.002):
        self.servos = {sid: ServoModel(sid, position=float((present or {}).get(sid, ax12.CENTRE))) for sid in ids}
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.device = os.ttyname(self.slave)
        self.tick_s = tick_s
        self.lock = threading.Lock()
        self.packets: list[bytes] = []  # every instruction packet received
        self.bytes_in = 0
        self._buf = bytearray()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._last = time.monotonic()

    # --------------------------------------------------------------- lifecycle
    def start(self) -> EmulatedBus:
        self._thread = threading.Thread(target=self._run, name="ax12-emulator", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread:
            self._thread.join(2.0)
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass

    def __enter__(self) -> EmulatedBus:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # ------------------------------------------------------------- inspection
    def goal(self, sid: int) -> int:
        with self.lock:
            return self.servos[sid].get(ax12.GOAL_POSITION)

    def register(self, sid: int, reg: tuple[int, int]) -> int:
        with self.lock:
            return self.servos[sid].get(reg)

    def inject(self, sid: int, **faults) -> None:
        """Set faults: no_reply, corrupt, gone (bool), error_bits (int); overload/overheating trip the alarm."""
        with self.lock:
            s = self.servos[sid]
            for k, v in faults.items():
                if not hasattr(s, k):
                    raise ValueError(f"unknown fault {k!r}")
                setattr(s, k, v)
            if s.error_bits & s.get(ax12.ALARM_SHUTDOWN):
                s.set(ax12.TORQUE_LIMIT, 0)  # alarm shutdown: the servo drops its torque
            if s.error_bits & 4:
                s.set(ax12.PRESENT_TEMPERATURE, 75)

    # ---------------------------------------------------------------- protocol
    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self.master], [], [], self.tick_s)
            except (OSError, ValueError):
                return
            now = time.monotonic()
            with self.lock:
                for s in self.servos.values():
                    s.step(now - self._last)
            self._last = now
            if not ready:
                continue
            try:
                chunk = os.read(self.master, 4096)
            except OSError:
                return
            self.bytes_in += len(chunk)
            self._buf.extend(chunk)
            for packet in self._packets():
                self._handle(packet)

    def _packets(self):
        buf = self._buf
        while True:
            start = buf.find(b"\xff\xff")
            if start < 0:
                del buf[:-1]
                return
            del buf[:start]
            if len(buf) < 4:
                return
            if buf[2] == 0xFF:  # a third 0xFF: shift by one
                del buf[0]
                continue
            length = buf[3]
            total = length + 4
            if len(buf) < total:
                return
            packet = bytes(buf[:total])
            del buf[:total]
            yield packet

    def _handle(self, packet: bytes) -> None:
        sid, inst = packet[2], packet[4]
        params = packet[5:-1]
        checksum_ok = (~sum(packet[2:-1]) & 0xFF) == packet[-1]
        self.packets.append(packet)
        if sid == ax12.BROADCAST_ID:
            if checksum_ok:
                with self.lock:
                    self._broadcast(inst, params)
            return
        with self.lock:
            s = self.servos.get(sid)
            if s is None or s.gone:
                return
            if not checksum_ok:
                reply = (16, b"")
            else:
                reply = self._execute(s, inst, params)
            level = s.get(ax12.STATUS_RETURN_LEVEL)
            delay = s.get(ax12.RETURN_DELAY_TIME) * 2e-6
            no_reply, corrupt = s.no_reply, s.corrupt
        if reply is None or no_reply:
            return
        if inst != ax12.INST_PING and (level == 0 or (level == 1 and inst != ax12.INST_READ)):
            return
        err, data = reply
        out = bytearray([0xFF, 0xFF, sid, len(data) + 2, err & 0x7F, *data])
        out.append(~sum(out[2:]) & 0xFF)
        if corrupt:
            out[-1] ^= 0x5A
        if delay > 0:
            time.sleep(delay)
        try:
            os.write(self.master, bytes(out))
        except OSError:
            pass

    def _execute(self, s: ServoModel, inst: int, params: bytes) -> tuple[int, bytes] | None:
        base = s.status_error()
        if inst == ax12.INST_PING:
            return base, b""
        if inst == ax12.INST_READ and len(params) == 2:
            addr, n = params
            if addr + n > ax12.CONTROL_TABLE_SIZE:
                return base | 8, b""
            return base, bytes(s.table[addr:addr + n])
        if inst == ax12.INST_WRITE and len(params) >= 2:
            return base | s.apply_write(params[0], bytes(params[1:])), b""
        if inst == ax12.INST_REG_WRITE and len(params) >= 2:
            s.registered = (params[0], bytes(params[1:]))
            return base, b""
        if inst == ax12.INST_ACTION:
            self._action(s)
            return base, b""
        if inst == ax12.INST_RESET:
            sid = s.servo_id
            fresh = ServoModel(sid)
            s.table[:] = fresh.table
            return base, b""
        return base | 64, b""  # instruction error

    def _action(self, s: ServoModel) -> None:
        if s.registered:
            s.apply_write(*s.registered)
            s.registered = None

    def _broadcast(self, inst: int, params: bytes) -> None:
        if inst == ax12.INST_SYNC_WRITE and len(params) >= 2:
            addr, n = params[0], params[1]
            body = params[2:]
            for i in range(0, len(body) - n, n + 1):
                s = self.servos.get(body[i])
                if s is not None and not s.gone:
                    s.apply_write(addr, bytes(body[i + 1:i + 1 + n]))
        elif inst == ax12.INST_ACTION:
            for s in self.servos.values():
                if not s.gone:
                    self._action(s)
        elif inst == ax12.INST_WRITE and len(params) >= 2:
            for s in self.servos.values():
                if not s.gone:
                    s.apply_write(params[0], bytes(params[1:]))


def parse_ids(text: str) -> list[int]:
    """'1..8' or '1,2,5' -> ids."""
    ids: list[int] = []
    for part in str(text).split(","):
        part = part.strip()
        if ".." in part:
            a, b = part.split("..", 1)
            ids.extend(range(int(a), int(b) + 1))
        elif part:
            ids.append(int(part))
    if not ids or any(not 0 <= i <= 253 for i in ids) or len(set(ids)) != len(ids):
        raise ValueError(f"servo ids must be distinct integers in 0..253, got {text!r}")
    return ids
