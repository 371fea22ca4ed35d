"""The loop's latencies with the installed nodes and the real rclpy, on a private ROS domain.

1. `/plan_gait` warm latency: 50 calls per robot (hexapod, centipede) after one warm-up call, client
   round trip, p50 and p95 (targets: hexapod p95 < 50 ms, centipede p95 < 0.5 s).
2. planner_node start-up: process start to the first answered `/plan_gait`, with an empty atlas cache
   (cold: the atlas is built) and with the cache it left (warm; target < 3 s), side by side.
3. Command-to-servo latency: a trajectory published to driver_node (emulated AX-12A bus in this process,
   real dynamixel-sdk in the node) to the first goal-position change on the emulated servo; and the same
   from the driver's STARTED stamp when the driver publishes execution_status.
The emulator and the nodes share the machine's 2 cores with this script: the numbers include that load.

    python benchmarks/bench_loop.py [--calls 50] [--robots hexapod,centipede] [--commands 10] [--grid N]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import rclpy  # first: importing it may re-execute this process (the ROS wheels' bootstrap)

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from contact_planner.processes import free_domain, node_exe, ros_args  # noqa: E402


def pct(xs, q) -> float:
    return float(np.percentile(np.asarray(xs), q))


class Client:
    def __init__(self):
        from rclpy.executors import SingleThreadedExecutor

        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("bench_loop", context=self.context)
        self.ex = SingleThreadedExecutor(context=self.context)
        self.ex.add_node(self.node)
        self._stop = threading.Event()
        self.th = threading.Thread(target=self._spin, daemon=True)
        self.th.start()

    def _spin(self):
        while not self._stop.is_set() and self.context.ok():
            self.ex.spin_once(timeout_sec=0.02)

    def call(self, client, req, timeout=300.0):
        fut = client.call_async(req)
        done = threading.Event()
        fut.add_done_callback(lambda _f: done.set())
        if not done.wait(timeout):
            raise RuntimeError(f"no answer from {client.srv_name} in {timeout} s")
        return fut.result()

    def close(self):
        self._stop.set()
        self.th.join(5)
        self.ex.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self.context.try_shutdown()


def start(name: str, params: dict, env: dict, log: Path) -> subprocess.Popen:
    return subprocess.Popen([node_exe(name), *ros_args(params)], env=env, stdout=open(log, "w"),
                            stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)


def stop(proc: subprocess.Popen) -> None:
    proc.send_signal(2)
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def plan_request(robot: str):
    from contact_planner_interfaces.srv import PlanGait

    return PlanGait.Request(robot=robot, direction="lateral", contact_switches=6)


def plan_until_ready(cl: Client, client, robot: str, timeout: float = 600.0):
    """The first successful answer (the node answers "atlas ... building" until the robot's atlas is ready)."""
    end = time.monotonic() + timeout
    while True:
        r = cl.call(client, plan_request(robot))
        if r.success:
            return r
        if "building" not in r.message or time.monotonic() > end:
            raise RuntimeError(f"{robot}: {r.message}")
        time.sleep(0.05)


def bench_plan(cl: Client, env: dict, robots: list[str], calls: int, grid: int | None, log_dir: Path) -> None:
    from contact_planner_interfaces.srv import PlanGait

    print(f"/plan_gait warm latency ({calls} calls after one warm-up, client round trip)")
    params = {"robots": "[" + ", ".join(robots) + "]", **({"grid": grid} if grid else {})}
    proc = start("planner_node", params, env, log_dir / "bench_planner_node.log")
    try:
        client = cl.node.create_client(PlanGait, "plan_gait")
        if not client.wait_for_service(timeout_sec=60):
            raise RuntimeError("planner_node did not come up")
        for robot in robots:
            t0 = time.perf_counter()
            r = plan_until_ready(cl, client, robot)
            first = time.perf_counter() - t0
            lat = []
            for _ in range(calls):
                t0 = time.perf_counter()
                r = cl.call(client, plan_request(robot))
                lat.append(time.perf_counter() - t0)
            print(f"  {robot:<10} p50 {pct(lat, 50) * 1e3:8.1f} ms   p95 {pct(lat, 95) * 1e3:8.1f} ms   "
                  f"(first call, atlas load or build: {first:.2f} s; solver alone {r.solve_time_s * 1e3:.1f} ms)")
        cl.node.destroy_client(client)
    finally:
        stop(proc)


def bench_startup(cl: Client, env: dict, robot: str, grid: int | None, log_dir: Path) -> None:
    from contact_planner_interfaces.srv import PlanGait

    print(f"planner_node start-up to the first answered /plan_gait ({robot})")
    params = {"robots": f"[{robot}]", **({"grid": grid} if grid else {})}
    with tempfile.TemporaryDirectory(prefix="bench-loop-cache-") as cache:
        e = dict(env, CONTACT_PLANNER_CACHE=cache)
        rows = []
        for label in ("cold (empty atlas cache)", "warm (atlas cached)"):
            client = cl.node.create_client(PlanGait, "plan_gait")
            t0 = time.perf_counter()
            proc = start("planner_node", params, e, log_dir / "bench_planner_startup.log")
            try:
                if not client.wait_for_service(timeout_sec=120):
                    raise RuntimeError("planner_node did not come up")
                t_srv = time.perf_counter() - t0
                plan_until_ready(cl, client, robot)
                t_first = time.perf_counter() - t0
            finally:
                stop(proc)
                cl.node.destroy_client(client)
            rows.append((label, t_srv, t_first))
        for label, t_srv, t_first in rows:
            print(f"  {label:<26} service up {t_srv:6.2f} s   first plan answered {t_first:6.2f} s")
        print(f"  cold / warm: {rows[0][2] / rows[1][2]:.1f}x")


def bench_command(cl: Client, env: dict, commands: int, log_dir: Path) -> None:
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from contact_planner.executor_node import duration_msg
    from hexapod_driver.config import load_driver_config
    from hexapod_driver.emulator import EmulatedBus

    try:
        from contact_planner_interfaces.msg import ExecutionStatus
    except ImportError:  # pragma: no cover
        ExecutionStatus = None
    cals = list(load_driver_config("hexapod").joints)
    names = [c.name for c in cals]
    print(f"command to servo: trajectory published -> first goal change on the emulated servo ({commands} runs;"
          " includes the wait for the next 50 Hz control step and one tick, 0.29 deg, of motion at 3 rad/s)")
    started: dict[str, float] = {}
    if ExecutionStatus is not None:
        def on_status(m):
            if m.state == ExecutionStatus.STARTED:
                started[m.trajectory_id] = m.start_stamp.sec + m.start_stamp.nanosec * 1e-9
        cl.node.create_subscription(ExecutionStatus, "execution_status", on_status, 50)
    pub = cl.node.create_publisher(JointTrajectory, "joint_trajectory", 10)
    with EmulatedBus([c.servo_id for c in cals]) as emu:
        proc = start("driver_node", {"port": emu.device, "latency_timer_ms": 4.0}, env,
                     log_dir / "bench_driver_node.log")
        try:
            deadline = time.monotonic() + 60
            while not cl.node.get_subscriptions_info_by_topic("/joint_trajectory"):
                if time.monotonic() > deadline or proc.poll() is not None:
                    raise RuntimeError("driver_node did not come up (log/bench_driver_node.log)")
                time.sleep(0.05)
            time.sleep(1.0)
            pub_to_goal, start_to_goal = [], []
            sid, cur = cals[0].servo_id, 0.0
            for k in range(commands):
                target = 0.3 if k % 2 == 0 else -0.3
                before = emu.goal(sid)
                msg = JointTrajectory(joint_names=names)
                msg.header.stamp = cl.node.get_clock().now().to_msg()
                tid = f"{msg.header.stamp.sec}.{msg.header.stamp.nanosec:09d}"
                for t, a in ((0.0, cur), (0.2, target), (0.5, target)):  # from where it holds, 3 rad/s
                    q = [0.0] * len(names)
                    q[0] = a
                    msg.points.append(JointTrajectoryPoint(positions=q, time_from_start=duration_msg(t)))
                cur = target
                t_pub, w_pub = time.monotonic(), time.time()
                pub.publish(msg)
                changed = None
                while time.monotonic() - t_pub < 5.0:
                    if emu.goal(sid) != before:
                        changed = time.monotonic()
                        break
                    time.sleep(0.0005)
                if changed is None:
                    raise RuntimeError("no goal write within 5 s (log/bench_driver_node.log)")
                pub_to_goal.append(changed - t_pub)
                time.sleep(0.2)
                if tid in started:
                    start_to_goal.append(w_pub + (changed - t_pub) - started[tid])
                time.sleep(1.0)  # let the trajectory end before the next
            print(f"  publish -> first goal write  p50 {pct(pub_to_goal, 50) * 1e3:6.1f} ms   "
                  f"p95 {pct(pub_to_goal, 95) * 1e3:6.1f} ms   max {max(pub_to_goal) * 1e3:6.1f} ms")
            if start_to_goal:
                print(f"  STARTED stamp -> goal write  p50 {pct(start_to_goal, 50) * 1e3:6.1f} ms   "
                      f"p95 {pct(start_to_goal, 95) * 1e3:6.1f} ms (driver clock vs wall clock, same machine)")
            else:
                print("  (the driver published no STARTED status: STARTED-to-goal not measured)")
        finally:
            stop(proc)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=50)
    ap.add_argument("--robots", default="hexapod,centipede")
    ap.add_argument("--commands", type=int, default=10)
    ap.add_argument("--grid", type=int, default=None, help="atlas grid (default: the robots' YAML)")
    ap.add_argument("--skip", default="", help="comma list of plan,startup,command to skip")
    args = ap.parse_args()
    shell = os.environ.get("ROS_DOMAIN_ID", "")
    domain = free_domain({0, int(shell)} if shell.isdigit() else {0})
    os.environ.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env = dict(os.environ)
    log_dir = ROOT / "log"
    log_dir.mkdir(exist_ok=True)
    print(f"bench_loop: ROS domain {domain}, {os.cpu_count()} cores")
    skip = set(filter(None, args.skip.split(",")))
    cl = Client()
    try:
        if "plan" not in skip:
            bench_plan(cl, env, args.robots.split(","), args.calls, args.grid, log_dir)
        if "startup" not in skip:
            bench_startup(cl, env, "hexapod", args.grid, log_dir)
        if "command" not in skip:
            bench_command(cl, env, args.commands, log_dir)
    finally:
        cl.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
