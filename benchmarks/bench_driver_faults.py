"""Fault table: time to the safe state and to recovery for injected bus faults, on the emulator.

The driver (DriverCore + DriverLoop at the node's defaults: 50 Hz control,
10 reads per servo per second, reply wait measured) runs in this process on
the real dynamixel-sdk; the emulated AX-12A chain (8 servos) runs in a child
process behind a fixed link, as a real chain would be behind
/dev/serial/by-id. Each fault is injected on leg_L2 (id 5) unless it is
bus-wide, the loop runs until the driver is in its safe state, then the fault
is cleared and the loop runs until it has recovered. Times are in 20 ms control
periods from the injection; "after the miss" counts from the first failed read
(of any servo). A warning-only fault is watched for 2 s (100 periods).
"goals sent" counts the sync writes the chain received between the injection
and the safe state. Machine load adds to every number (2 shared cores).

    python benchmarks/bench_driver_faults.py [--markdown]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import threading
import time

from hexapod_driver import ax12
from hexapod_driver.bus import DynamixelBus
from hexapod_driver.config import load_driver_config
from hexapod_driver.driver import DriverCore
from hexapod_driver.emulator import EmulatorProcess
from hexapod_driver.loop import DriverLoop

PERIOD_S = 0.02
SID = 5  # leg_L2
ALL = list(range(1, 9))

# name: (inject, clear); each takes the emulator
FAULTS = {
    "no reply": (lambda e: e.inject(SID, no_reply=True), lambda e: e.inject(SID, no_reply=False)),
    "bad checksum": (lambda e: e.inject(SID, corrupt=True), lambda e: e.inject(SID, corrupt=False)),
    "short reply (valid packet, 4 of 8 bytes)": (lambda e: e.inject(SID, short_reply=True),
                                                 lambda e: e.inject(SID, short_reply=False)),
    "overload": (lambda e: e.inject(SID, error_bits=32), lambda e: e.inject(SID, error_bits=0)),
    "overheating": (lambda e: e.inject(SID, error_bits=4), lambda e: (e.inject(SID, error_bits=0),
                                                                      e.set_register(SID, ax12.PRESENT_TEMPERATURE,
                                                                                     40))),
    "vanished servo": (lambda e: e.inject(SID, gone=True), lambda e: e.inject(SID, gone=False)),
    "whole bus silent": (lambda e: [e.inject(i, no_reply=True) for i in ALL],
                         lambda e: [e.inject(i, no_reply=False) for i in ALL]),
    "alarm shutdown (input voltage in the mask)": (lambda e: e.inject(2, error_bits=1),
                                                   lambda e: e.inject(2, error_bits=0)),
    "input voltage (warning only)": (lambda e: e.inject(SID, error_bits=1), lambda e: e.inject(SID, error_bits=0)),
    "port gone": (lambda e: e.unplug(), lambda e: e.replug()),
}


def steady(core: DriverCore, loop: DriverLoop, seconds: float = 1.0) -> int:
    """Run until `seconds` pass without a safe state; returns the spurious safe states seen meanwhile."""
    never, spurious = threading.Event(), 0
    for _ in range(20):
        loop.run(never, until=lambda: not core.safe, timeout_s=5.0)
        loop.run(never, until=lambda: core.safe, timeout_s=seconds)
        if not core.safe:
            return spurious
        spurious += 1
    raise RuntimeError(f"the driver does not stay out of the safe state: {core.safe_reason}")


def measure(emu, core: DriverCore, loop: DriverLoop, name: str, timeout_s: float = 5.0) -> dict:
    inject, clear = FAULTS[name]
    never = threading.Event()
    spurious = steady(core, loop)
    sid = 2 if name.startswith("alarm") else SID
    h = core.health[core.config.joints[sid - 1].name]
    before = sum(x.comm_errors_total for x in core.health.values())
    first_miss: list[float] = []

    def safe_now() -> bool:
        if not first_miss and sum(x.comm_errors_total for x in core.health.values()) > before:
            first_miss.append(time.monotonic())
        return core.safe

    t0 = time.monotonic()
    inject(emu)
    loop.run(never, until=safe_now, timeout_s=2.0 if "warning" in name else timeout_s)
    t_safe = time.monotonic() if core.safe else None
    snap = core.snapshot()
    servo_level, servo_msg = snap.health[h.name].level(time.monotonic(), core.comm_window_s)
    goals = len(emu.sync_times(t0)) - (len(emu.sync_times(t_safe)) if t_safe else 0) if name != "port gone" else 0
    t1 = time.monotonic()
    clear(emu)
    loop.run(never, until=lambda: not core.safe, timeout_s=timeout_s)
    t_ok = time.monotonic() if not core.safe else None
    loop.run(never, timeout_s=0.2)
    after = core.snapshot().health[h.name].level(time.monotonic(), core.comm_window_s)
    return {
        "fault": name,
        "safe_periods": None if t_safe is None else (t_safe - t0) / PERIOD_S,
        "after_miss": None if (t_safe is None or not first_miss) else (t_safe - first_miss[0]) / PERIOD_S,
        "goals": goals,
        "diag": f"{['OK', 'WARN', 'ERROR'][servo_level]}: {servo_msg}",
        "node": "ERROR: " + snap.safe_reason if snap.safe else "OK",
        "recovery_s": None if t_ok is None else t_ok - t1,
        "after": f"{['OK', 'WARN', 'ERROR'][after[0]]}: {after[1]}",
        "spurious": spurious,
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--markdown", action="store_true", help="print the table as markdown")
    ap.add_argument("--reply-wait-ms", type=float, default=0.0, help="0: the driver's own (4 x measured, >= 5)")
    args = ap.parse_args()
    config = load_driver_config("hexapod")
    link = os.path.join(tempfile.mkdtemp(prefix="ax12-"), "ttyEMU")
    emu = EmulatorProcess(ALL, link=link)
    rows = []
    try:
        emu.set_register(2, ax12.ALARM_SHUTDOWN, 36 | 1)  # body_joint_2 also shuts down on input voltage
        bus = DynamixelBus(link, latency_timer_ms=4.0)
        core = DriverCore(bus, config, log=lambda m: None)
        core.open()
        core.startup()
        med, wait = core.tune_reply_wait()
        if args.reply_wait_ms > 0:
            wait = args.reply_wait_ms
            bus.set_reply_wait_ms(wait)
        loop = DriverLoop(core, 1 / PERIOD_S, 10.0)
        print(f"missing after {core.missing_timeout_s * 1e3:g} ms without a reply (at least 2 reads)")
        print(f"measured read {med:.2f} ms, reply wait {wait:.1f} ms, load average {os.getloadavg()[0]:.1f}")
        for name in FAULTS:
            rows.append(measure(emu, core, loop, name))
        core.shutdown("torque_off")
        bus.close()
    finally:
        emu.stop()

    print(f"spurious safe states in the steady phases (a missed reply the emulator was too slow for): "
          f"{sum(r['spurious'] for r in rows)} in about {len(rows)} s of steady running")

    def f(v, fmt):
        return "never" if v is None else format(v, fmt)

    head = ["fault", "to safe state (periods)", "after the miss", "goals sent", "servo diagnostics",
            "node diagnostics", "recovery (s)", "servo after"]
    if args.markdown:
        print("| " + " | ".join(head) + " |")
        print("|" + "---|" * len(head))
    for r in rows:
        cells = [r["fault"], f(r["safe_periods"], ".1f"), f(r["after_miss"], ".1f"), str(r["goals"]), r["diag"],
                 r["node"][:70], f(r["recovery_s"], ".2f"), r["after"]]
        print(("| " + " | ".join(cells) + " |") if args.markdown else "  ".join(cells))


if __name__ == "__main__":
    main()
