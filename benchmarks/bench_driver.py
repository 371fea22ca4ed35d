"""Driver loop against the pty emulator with the real dynamixel-sdk: rate, jitter, bytes, read time.

Runs the same schedule as driver_node's bus thread (sleep until the next
control or feedback slot) with 8 emulated AX-12A servos and prints the
achieved control rate, the p50/p99 of the control period, bytes per control
cycle against what 1 Mbps allows, and the per-servo feedback read time.
The emulator is Python on the same 2 cores, so the numbers are software
overhead, not a real bus (no USB latency timer).

    python benchmarks/bench_driver.py [--seconds 5] [--rates 50,100,200]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from contact_planner.robot import load_robot
from hexapod_driver import ax12
from hexapod_driver.bus import DynamixelBus, read_bytes, sync_write_bytes
from hexapod_driver.driver import DriverCore, validate_trajectory
from hexapod_driver.emulator import EmulatedBus


def run(rate: float, feedback: float, seconds: float) -> dict:
    cals = ax12.calibrations_from_robot(load_robot("hexapod"))
    with EmulatedBus([c.servo_id for c in cals]) as emu:
        bus = DynamixelBus(emu.device, latency_timer_ms=4.0)
        bus.open()
        core = DriverCore(bus, cals, log=lambda m: None)
        core.startup()
        names = [c.name for c in cals]
        t = np.linspace(0.1, seconds, 200)
        q = np.zeros((len(t), len(names)))
        q[:, 0] = 0.5 * np.sin(2 * np.pi * t / 2.0)
        core.accept(validate_trajectory(names, t, q, {c.name: c for c in cals}), time.monotonic())
        ctrl_dt, fb_dt = 1 / rate, 1 / (feedback * len(cals))
        stamps, reads = [], []
        start = now = time.monotonic()
        next_ctrl = next_fb = now
        cpu0 = time.process_time()
        while now - start < seconds:
            if now >= next_ctrl:
                stamps.append(now)
                core.control_step(now)
                next_ctrl = max(next_ctrl + ctrl_dt, now)
            if now >= next_fb:
                r0 = time.perf_counter()
                core.feedback_step(now)
                reads.append(time.perf_counter() - r0)
                next_fb = max(next_fb + fb_dt, now)
            wait = min(next_ctrl, next_fb) - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            now = time.monotonic()
        cpu = time.process_time() - cpu0
        bus.close()
    period = np.diff(stamps)
    return {"rate": rate, "achieved": len(stamps) / seconds, "p50": np.percentile(period, 50) * 1e3,
            "p99": np.percentile(period, 99) * 1e3, "read_ms": np.median(reads) * 1e3,
            "cpu": cpu / seconds}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--rates", default="50,100,200")
    ap.add_argument("--feedback", type=float, default=20.0, help="reads per servo per second")
    args = ap.parse_args()
    sync = sync_write_bytes(8, 4)
    print(f"8 servos: {sync} B per control cycle (goal + speed sync write) = {sync * 10 / 1e3:.2f} ms at 1 Mbps; "
          f"a status read is {read_bytes(8)} B = {read_bytes(8) * 10 / 1e3:.2f} ms on the wire")
    print("  control Hz  achieved Hz  period p50 (ms)  p99 (ms)  read/servo (ms)  CPU of this process")
    for rate in (float(r) for r in args.rates.split(",")):
        r = run(rate, args.feedback, args.seconds)
        print(f"  {rate:>10.0f}  {r['achieved']:>11.1f}  {r['p50']:>15.2f}  {r['p99']:>8.2f}  {r['read_ms']:>15.3f}"
              f"  {r['cpu']:.0%}")
        wire = rate * sync + args.feedback * 8 * read_bytes(8)
        print(f"              wire use {wire:.0f} B/s = {wire * 10 / 1e6:.1%} of 1 Mbps")


if __name__ == "__main__":
    main()
