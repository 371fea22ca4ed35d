"""Control period while big trajectories arrive: driver_node as installed, the emulator in a child process.

The emulated chain time-stamps every sync write it receives, so the control
period is measured from outside the driver. Windows: 3 s idle; 3 s from a 10,000-point trajectory; 3 s from
publishing a trajectory at the default size cap (100,000 points, accepted:
parsed and validated off the bus thread); 3 s from publishing 1,000,000 points
(refused from the serialized size before deserializing). Prints p50 / p99 /
max of the period per window against the nominal 20 ms. Runs on the shell's
ROS_DOMAIN_ID with localhost discovery.

    python benchmarks/bench_driver_big_trajectory.py
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from trajectory_msgs.msg import JointTrajectory

from contact_planner_interfaces.msg import ExecutionStatus
from hexapod_driver.config import load_driver_config
from hexapod_driver.emulator import EmulatorProcess
from hexapod_driver.trajectory_msg import to_msg

ROOT = Path(__file__).resolve().parent.parent
EXE = ROOT / "install" / "contact_planner" / "lib" / "contact_planner" / "driver_node"


def periods(emu, t0: float, t1: float) -> np.ndarray:
    t = np.array([x for x in emu.sync_times(t0) if x <= t1])
    return np.diff(t) * 1e3


def main() -> None:
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    names = load_driver_config("hexapod").names
    (ROOT / "log").mkdir(exist_ok=True)
    with EmulatorProcess(list(range(1, 9))) as emu, open(ROOT / "log" / "bench_driver_big_trajectory.log", "w") as log:
        proc = subprocess.Popen([str(EXE), "--ros-args", "-p", f"port:={emu.device}", "-p", "latency_timer_ms:=4.0",
                                 "-p", "reply_wait_ms:=20.0"], stdout=log, stderr=subprocess.STDOUT)
        rclpy.init()
        node = rclpy.create_node("bench_big_trajectory")
        status: list[ExecutionStatus] = []
        node.create_subscription(ExecutionStatus, "execution_status", status.append, 50)
        pub = node.create_publisher(JointTrajectory, "joint_trajectory", 10)
        ex = SingleThreadedExecutor()
        ex.add_node(node)
        threading.Thread(target=ex.spin, daemon=True).start()
        try:
            deadline = time.monotonic() + 30
            while (node.count_subscribers("/joint_trajectory") == 0 or len(emu.sync_times()) < 50) \
                    and time.monotonic() < deadline:
                time.sleep(0.1)
            rows = []
            t0 = time.monotonic()
            time.sleep(3.0)
            rows.append(("idle", periods(emu, t0, t0 + 3.0), ""))
            for n, sid in ((10_000, 3), (100_000, 1), (1_000_000, 2)):
                t = np.arange(1, n + 1) * 0.02
                q = np.zeros((n, len(names)))
                msg = to_msg(names, t, q, stamp=(99, sid))
                t0 = time.monotonic()
                pub.publish(msg)
                t_pub = time.monotonic() - t0
                time.sleep(3.0)
                time.sleep(2.0 if not any(m.trajectory_id == f"99.{sid:09d}" for m in status) else 0.0)
                got = [m for m in status if m.trajectory_id == f"99.{sid:09d}"]
                what = f"{['ACCEPTED', 'REJECTED'][got[0].state] if got else 'no status'}" + (
                    f": {got[0].message[:60]}" if got and got[0].state == 1 else "")
                rows.append((f"{n:,} points (publish {t_pub:.1f} s)", periods(emu, t0, t0 + 3.0), what))
            print(f"control period (ms, nominal 20, 2x = 40), load average {os.getloadavg()[0]:.1f}")
            print(f"  {'window':<34} {'periods':>7} {'p50':>6} {'p99':>6} {'max':>6}  driver said")
            for label, p, what in rows:
                print(f"  {label:<34} {len(p):>7} {np.percentile(p, 50):>6.1f} {np.percentile(p, 99):>6.1f} "
                      f"{p.max():>6.1f}  {what}")
        finally:
            proc.terminate()
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
            ex.shutdown()
            node.destroy_node()
            rclpy.try_shutdown()
    sys.exit(0)


if __name__ == "__main__":
    main()
