"""The loop's latencies with the installed nodes and the real rclpy, on a private ROS domain.

1. `/plan_gait` warm latency: 50 calls per robot (hexapod, centipede) after one warm-up call, client
   round trip, p50 and p95 (targets: hexapod p95 < 50 ms, centipede p95 < 0.5 s).
2. planner_node start-up serving `--robots` (the first is the default robot): process start to service up,
   to each robot's first answered `/plan_gait` (client) and to its "atlas ready" log line (node), with an
   empty atlas cache (cold: every atlas built) and then `--warm-runs` times with the cache it left (warm;
   target < 3 s for the default robot), side by side. The client-side times include DDS discovery of the
   new process (with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST it sometimes waits for Fast DDS's next
   participant announcement, about 3 s): the p50 and the max show it.
3. Command-to-servo latency: a trajectory published to driver_node (emulated AX-12A bus in this process,
   real dynamixel-sdk in the node) to the first goal-position change on the emulated servo; and the same
   from the driver's STARTED stamp when the driver publishes execution_status.
The emulator and the nodes share the machine's 2 cores with this script: the numbers include that load.

    python benchmarks/bench_loop.py [--calls 50] [--robots hexapod,centipede] [--commands 10] [--warm-runs 5] [--grid N]
"""

from __future__ import annotations

import argparse
import os
import re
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

from contact_planner.ros.processes import free_domain, node_exe, ros_args  # noqa: E402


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


def ready_stamps(log: Path) -> dict[str, float]:
    """Wall-clock stamps (s) of the planner_node log's "atlas for ROBOT ... ready" lines."""
    out: dict[str, float] = {}
    for line in log.read_text(errors="replace").splitlines():
        m = re.search(r"\[(\d+\.\d+)\] \[planner_node\]: atlas for (\S+) .*: ready", line)
        if m:
            out.setdefault(m.group(2), float(m.group(1)))
    return out


def startup_run(cl: Client, env: dict, robots: list[str], grid: int | None, log: Path) -> dict[str, float]:
    """One planner_node start: seconds from process start to service up, to each robot's first answered
    plan (client side), and to each robot's "ready" log line (node side)."""
    from contact_planner_interfaces.srv import PlanGait

    params = {"robots": "[" + ", ".join(robots) + "]", "robot": robots[0], **({"grid": grid} if grid else {})}
    client = cl.node.create_client(PlanGait, "plan_gait")
    t_wall, t0 = time.time(), time.perf_counter()
    proc = start("planner_node", params, env, log)
    out = {}
    try:
        if not client.wait_for_service(timeout_sec=120):
            raise RuntimeError("planner_node did not come up")
        out["service"] = time.perf_counter() - t0
        for robot in robots:
            plan_until_ready(cl, client, robot)
            out[f"plan {robot}"] = time.perf_counter() - t0
    finally:
        stop(proc)
        cl.node.destroy_client(client)
    for robot, stamp in ready_stamps(log).items():
        out[f"ready {robot}"] = stamp - t_wall
    return out


def bench_startup(cl: Client, env: dict, robots: list[str], grid: int | None, warm_runs: int, log_dir: Path) -> None:
    print(f"planner_node start-up, robots [{', '.join(robots)}] ({robots[0]} the default robot): process start to "
          "the first answered /plan_gait per robot (client), and to the node's own 'atlas ready' log line")
    log = log_dir / "bench_planner_startup.log"
    with tempfile.TemporaryDirectory(prefix="bench-loop-cache-") as cache:
        e = dict(env, CONTACT_PLANNER_CACHE=cache)
        cold = startup_run(cl, e, robots, grid, log)  # builds every atlas (waits for all: the warm runs load them)
        warm = [startup_run(cl, e, robots, grid, log) for _ in range(warm_runs)]
    cols = ["service", *[f"{k} {r}" for r in robots for k in ("ready", "plan")]]
    print("  " + " " * 22 + "".join(f"{c:>17}" for c in cols))
    print(f"  {'cold (empty cache)':<22}" + "".join(f"{cold.get(c, float('nan')):16.2f}s" for c in cols))
    for q, label in ((50, f"warm p50 of {warm_runs}"), (100, f"warm max of {warm_runs}")):
        print(f"  {label:<22}" + "".join(f"{pct([w.get(c, float('nan')) for w in warm], q):16.2f}s" for c in cols))
    first = f"plan {robots[0]}"
    print(f"  {robots[0]} first plan: cold {cold[first]:.2f} s, warm p50 {pct([w[first] for w in warm], 50):.2f} s "
          f"(target < 3 s); the gap between the node's 'ready' and the client's answer is DDS discovery")


def bench_command(cl: Client, env: dict, commands: int, log_dir: Path) -> None:
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from contact_planner.ros.messages import duration_msg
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
    ap.add_argument("--warm-runs", type=int, default=5, help="warm start-ups measured (p50 and max printed)")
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
            bench_startup(cl, env, args.robots.split(","), args.grid, args.warm_runs, log_dir)
        if "command" not in skip:
            bench_command(cl, env, args.commands, log_dir)
    finally:
        cl.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
