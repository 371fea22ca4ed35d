"""Driver loop against the pty emulator with the real dynamixel-sdk: rate, jitter, bytes, read time.

Runs driver_node's own scheduler (`DriverLoop`: sleep until the next
control or feedback slot) with 8 emulated AX-12A servos and prints the
achieved control rate, the p50/p99 of the control period, bytes per control
cycle against what 1 Mbps allows, and the per-servo feedback read time.
The emulator is Python on the same 2 cores, so the numbers are software
overhead, not a real bus (no USB latency timer).

    python benchmarks/bench_driver.py [--seconds 5] [--rates 50,100,200]
"""

from __future__ import annotations

import argparse
import threading
import time

import numpy as np

from hexapod_driver.bus import DynamixelBus, read_bytes, sync_write_bytes
from hexapod_driver.config import load_driver_config
from hexapod_driver.driver import DriverCore
from hexapod_driver.emulator import EmulatedBus
from hexapod_driver.loop import DriverLoop
from hexapod_driver.motion import validate_trajectory


def run(rate: float, feedback: float, seconds: float) -> dict:
    config = load_driver_config("hexapod")
    with EmulatedBus([c.servo_id for c in config.joints]) as emu:
        bus = DynamixelBus(emu.device, latency_timer_ms=4.0)
        core = DriverCore(bus, config, log=lambda m: None)
        core.open()
        core.startup()
        core.tune_reply_wait()
        names = config.names
        t = np.linspace(0.1, seconds, 200)
        q = np.zeros((len(t), len(names)))
        q[:, 0] = 0.5 * np.sin(2 * np.pi * t / 2.0)
        loop = DriverLoop(core, rate, feedback)
        loop.submit(validate_trajectory(names, t, q, config))
        cpu0 = time.process_time()
        loop.run(threading.Event(), timeout_s=seconds)
        cpu = time.process_time() - cpu0
        n = len(loop.periods)
        bus.close()
    period = np.array(loop.periods)
    return {"rate": rate, "achieved": (n + 1) / seconds, "p50": np.percentile(period, 50) * 1e3,
            "p99": np.percentile(period, 99) * 1e3, "read_ms": np.median(loop.read_times) * 1e3,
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
