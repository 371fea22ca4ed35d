"""An AX-12A chain that speaks Protocol 1.0 on a pseudo-terminal.

The real dynamixel-sdk opens `device` (the pty's slave) like /dev/ttyUSB0.
Each emulated servo has its own control table; the chain answers ping,
read, write, reg write / action, reset and sync write, checks checksums,
honours the status return level and the return delay time, moves Present
Position toward Goal Position at the Moving Speed, and drops the torque limit
on an alarm-shutdown fault. Faults are injected per servo: no reply,
corrupted checksum, a too-short reply, error bits (overload, overheating, ...), or gone.
"""

from __future__ import annotations

import os
import select
import threading
import time
import tty
from collections.abc import Callable

from . import ax12
from .servo_model import ServoModel

# Driver settings for this emulator. It is Python on the computer's own cores, not hardware: on a loaded
# 2-core machine a reply takes 10 ms and more, and the emulator (or the driver) can be starved for about
# 0.3 s (measured at load average 8-11: up to 11 status reads in a row unanswered, at reply wait 20 ms), and
# up to 0.85 s when other emulators and drivers at the same raised priority share the cores (load 5-8, the
# chain's own longest pause, printed at exit; three safe states in 3 minutes of `ros2 launch ... sim:=true`
# at a 500 ms timeout, none at 1000 ms).
EMULATED_REPLY_WAIT_MS = 20.0  # per-read reply wait (hardware: measured, a few ms)
EMULATED_MISSING_TIMEOUT_MS = 1000.0  # no reply for this long: an emulated servo is missing (hardware: 10 ms)
EMULATED_NICE = -10  # emulator and driver: the emulated servos answer within the reply wait on a loaded machine
EMULATED_LATENCY_TIMER_MS = 4.0  # a pty has no USB latency timer; the first reply wait is 2 x this + 2 ms
# The one place of the settings for nodes on this emulator (`contact-planner loop` and `ros2 launch ... sim:=true`):
# the driver's reply wait and missing timeout above; a 60 Hz simulated capture (the paper's 120 Hz costs a
# loaded 2-core machine twice the CPU) whose gaps are this machine's scheduling (evaluation's max gap 1 s).
SIM_NODE_PARAMS: dict[str, dict[str, float]] = {
    "driver_node": {"latency_timer_ms": EMULATED_LATENCY_TIMER_MS, "reply_wait_ms": EMULATED_REPLY_WAIT_MS,
                    "missing_timeout_ms": EMULATED_MISSING_TIMEOUT_MS},
    "sim_robot_node": {"rate_hz": 60.0},
    "evaluation_node": {"max_gap_s": 1.0},
}


class EmulatedBus:
    """A chain of emulated AX-12A servos on a pty; `device` is the path to open."""

    def __init__(self, ids: list[int], present: dict[int, int] | None = None, tick_s: float = 0.002,
                 link: str | None = None):
        self.servos = {sid: ServoModel(sid, position=float((present or {}).get(sid, ax12.CENTRE))) for sid in ids}
        self.link = link  # a stable path (like /dev/serial/by-id/...) that points at the present pty
        self._open_pty()
        self.tick_s = tick_s
        self.lock = threading.Lock()
        self.packets: list[bytes] = []  # every instruction packet received
        self.sync_stamps: list[float] = []  # monotonic arrival time of every sync write
        self.bytes_in = 0
        self._buf = bytearray()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._last = time.monotonic()
        self.longest_pause_s = 0.0  # longest time between two passes of the serving loop (s): starvation

    def _open_pty(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.device = os.ttyname(self.slave)
        self.make_link()

    def make_link(self) -> None:
        """Point `link` (if any) at the present pty, atomically."""
        if self.link:
            tmp = f"{self.link}.tmp"
            if os.path.lexists(tmp):
                os.unlink(tmp)
            os.symlink(self.device, tmp)
            os.replace(tmp, self.link)

    # --------------------------------------------------------------- lifecycle
    def unplug(self) -> None:
        """The adapter is pulled: the pty goes away (the driver's reads fail), the link disappears."""
        self.stop()
        if self.link and os.path.lexists(self.link):
            os.unlink(self.link)

    def replug(self) -> None:
        """The adapter is back: a new pty behind the same link, the servos as they were."""
        self._stop = threading.Event()
        self._buf.clear()
        self._open_pty()
        self.start()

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

    def set_register(self, sid: int, reg: tuple[int, int], value: int) -> None:
        with self.lock:
            self.servos[sid].set(reg, value)

    def sync_times(self, since: float = 0.0) -> list[float]:
        """Arrival times (monotonic s) of the sync writes since `since`."""
        with self.lock:
            return [t for t in self.sync_stamps if t >= since]

    def inject(self, sid: int, **faults) -> None:
        """Set faults: no_reply, corrupt, short_reply, gone (bool), error_bits (int); overload/overheating trip
        the alarm."""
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

    def step_servos(self, dt: float) -> None:
        """Advance every servo by dt seconds (called with the lock held); a physics world overrides it."""
        for s in self.servos.values():
            s.step(dt)

    # ---------------------------------------------------------------- protocol
    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self.master], [], [], self.tick_s)
            except (OSError, ValueError):
                return
            now = time.monotonic()
            self.longest_pause_s = max(self.longest_pause_s, now - self._last)
            with self.lock:
                self.step_servos(now - self._last)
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
            if inst == ax12.INST_SYNC_WRITE:
                self.sync_stamps.append(time.monotonic())
            if checksum_ok:
                with self.lock:
                    self._broadcast(inst, params)
            return
        with self.lock:
            s = self.servos.get(sid)
            if s is None or s.gone:
                return
            reply: tuple[int, bytes] | None
            if not checksum_ok:
                reply = (16, b"")
            else:
                reply = self._execute(s, inst, params)
            level = s.get(ax12.STATUS_RETURN_LEVEL)
            delay = s.get(ax12.RETURN_DELAY_TIME) * 2e-6
            no_reply, corrupt, short = s.no_reply, s.corrupt, s.short_reply
        if reply is None or no_reply:
            return
        if inst != ax12.INST_PING and (level == 0 or (level == 1 and inst != ax12.INST_READ)):
            return
        err, data = reply
        if short and inst == ax12.INST_READ:
            data = data[:len(data) // 2]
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


def _serve(conn, ids, present, link) -> None:
    """Child process of EmulatorProcess: run an EmulatedBus and answer calls on `conn`.

    It asks for a higher scheduling priority where allowed: a servo chain is hardware that answers
    on time however busy the computer is (on a loaded machine an emulator that waits for a core
    would make the driver see replies go missing)."""
    try:
        os.nice(-10)
    except OSError:
        pass
    emu = EmulatedBus(ids, present, link=link).start()
    conn.send(emu.device)
    while True:
        try:
            name, args, kwargs = conn.recv()
        except (EOFError, OSError):
            emu.stop()
            return
        try:
            out = getattr(emu, name)(*args, **kwargs)
            conn.send((True, emu.device if name in ("replug", "device") else out))
        except Exception as exc:  # noqa: BLE001 - handed back to the caller
            conn.send((False, exc))
        if name == "stop":
            return


class EmulatorProcess:
    """An EmulatedBus in a child process (its own interpreter and GIL, as a real chain would be):
    the same start/stop, goal, register, inject, unplug and replug over a pipe."""

    def __init__(self, ids: list[int], present: dict[int, int] | None = None, link: str | None = None):
        import multiprocessing

        ctx = multiprocessing.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_serve, args=(child, ids, present, link), daemon=True)
        self._proc.start()
        if not self._conn.poll(30):
            self._proc.kill()
            raise RuntimeError("emulator process did not start")
        self.device = self._conn.recv()
        self.link = link
        self._lock = threading.Lock()

    def _ask(self, name: str, *args, **kwargs):
        with self._lock:
            self._conn.send((name, args, kwargs))
            ok, out = self._conn.recv()
        if not ok:
            raise out
        return out

    def goal(self, sid: int) -> int:
        return self._ask("goal", sid)

    def register(self, sid: int, reg: tuple[int, int]) -> int:
        return self._ask("register", sid, reg)

    def inject(self, sid: int, **faults) -> None:
        self._ask("inject", sid, **faults)

    def set_register(self, sid: int, reg: tuple[int, int], value: int) -> None:
        self._ask("set_register", sid, reg, value)

    def sync_times(self, since: float = 0.0) -> list[float]:
        return self._ask("sync_times", since)

    def unplug(self) -> None:
        self._ask("unplug")

    def replug(self) -> None:
        self.device = self._ask("replug")

    def start(self) -> EmulatorProcess:
        return self

    def stop(self) -> None:
        if self._proc.is_alive():
            try:
                self._ask("stop")
            except (EOFError, OSError):
                pass
            self._proc.join(5)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join(5)

    def __enter__(self) -> EmulatorProcess:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def serve(ids: list[int], link: str | None = None, duration_s: float = 0.0, quiet_s: float = 1.0,
          linger_s: float = 10.0, poll_s: float = 0.05) -> int:
    """`contact-planner emulate-bus`: serve an emulated chain until a stop, then outlive the driver.

    SIGINT, SIGTERM or the parent's exit (a launch that is gone) do not end it at once: the chain answers
    on until nobody has written to it for `quiet_s` (the driver has applied its shutdown policy and let go
    of the port), at most `linger_s`, so a launch's Ctrl-C, which signals every process together, still
    lets the driver turn the torque off. At exit it prints the servos' torque (stderr) and removes the link.
    """
    import signal
    import sys

    try:  # a servo chain is hardware that answers on time however busy the computer is
        os.nice(EMULATED_NICE)
    except OSError:
        pass
    emu = EmulatedBus(ids, link=link).start()
    parent = os.getppid()
    stop_at: list[float] = []

    def say(text: str) -> None:  # stderr may be a broken pipe once a launch is gone: never fail on it
        try:
            print(text, file=sys.stderr, flush=True)
        except OSError:
            pass

    def on_signal(signum, _frame) -> None:
        if not stop_at:
            stop_at.append(time.monotonic())
            say(f"emulate-bus: signal {signum}: answering until the bus is quiet for {quiet_s:g} s "
                f"(at most {linger_s:g} s)")

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)
    print(emu.device, flush=True)
    say(f"emulating AX-12A ids {ids} (Protocol 1.0) on {emu.device}{f' (link {link})' if link else ''}; "
        "Ctrl-C to stop")
    _answer_until_quiet(emu, parent, stop_at, duration_s, quiet_s, linger_s, poll_s, say)
    _stop_and_report(emu, ids, link, say)
    return 0


def _answer_until_quiet(emu: EmulatedBus, parent: int, stop_at: list[float], duration_s: float, quiet_s: float,
                        linger_s: float, poll_s: float, say: Callable[[str], None]) -> None:
    """Serve until a stop (a signal's time in stop_at, the parent's exit, duration_s over) and then until
    nobody wrote to the chain for quiet_s, at most linger_s after the stop (s)."""
    t0 = time.monotonic()
    seen, last_rx = emu.bytes_in, t0
    while True:
        time.sleep(poll_s)
        now = time.monotonic()
        if emu.bytes_in != seen:
            seen, last_rx = emu.bytes_in, now
        if not stop_at and (os.getppid() != parent or (duration_s > 0 and now - t0 >= duration_s)):
            stop_at.append(now)
            if os.getppid() != parent:
                say("emulate-bus: parent process gone: stopping once the bus is quiet")
        if stop_at and (now - max(stop_at[0], last_rx) >= quiet_s or now - stop_at[0] >= linger_s
                        or duration_s > 0 and now - t0 >= duration_s):
            return


def _stop_and_report(emu: EmulatedBus, ids: list[int], link: str | None, say: Callable[[str], None]) -> None:
    """Stop the chain, remove its link, say which servos hold torque at exit and the chain's longest pause."""
    with emu.lock:
        on = [sid for sid, sv in emu.servos.items() if sv.get(ax12.TORQUE_ENABLE)]
    emu.stop()
    if link and os.path.islink(link) and os.readlink(link) == emu.device:
        os.unlink(link)
    say(f"emulate-bus: at exit torque off on all {len(ids)} servos" if not on else
        f"emulate-bus: at exit torque ON on ids {on}")
    say(f"emulate-bus: longest pause of the chain {emu.longest_pause_s:.3f} s (its loop ticks every "
        f"{emu.tick_s * 1e3:g} ms)")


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
