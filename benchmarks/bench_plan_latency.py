"""Fast /plan_gait latency alone and while a long plan (plan_gait_long, path optimise) runs, side by side.

The installed planner_node on a private ROS domain (localhost only): warm /plan_gait calls for
`--during` s (at least `--calls`; hexapod, lateral, 6 switches; client round trip) with nothing else
running in the node; then a plan_gait_long goal (path optimise, `--budget` s) and, once it reports its
first gait, the same calls again for `--during` s while it searches; then the goal is cancelled: the
time to its result and the best value it returns. Target: hexapod p95 under 50 ms during the search. The
node, its worker process and this script share the machine's cores: the numbers include that load (and
whatever else runs).

    python benchmarks/bench_plan_latency.py [--calls 50] [--during 30] [--budget 120] [--domain N] [--grid N]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

import rclpy  # noqa: F401  first: importing it may re-execute this process (the ROS wheels' bootstrap)

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_loop import Client, pct, plan_until_ready, start, stop  # noqa: E402

from contact_planner.ros.closed_loop import in_spin  # noqa: E402
from contact_planner.ros.processes import free_domain  # noqa: E402


def fast_calls(cl: Client, client, calls: int, for_s: float = 0.0) -> list[float]:
    """Latencies (s) of `calls` calls, or as many as `for_s` seconds take if that is more."""
    from contact_planner_interfaces.srv import PlanGait

    lat: list[float] = []
    end = time.monotonic() + for_s
    while len(lat) < calls or time.monotonic() < end:
        t0 = time.perf_counter()
        r = cl.call(client, PlanGait.Request(robot="hexapod", direction="lateral", contact_switches=6))
        lat.append(time.perf_counter() - t0)
        if not r.success:
            raise RuntimeError(f"/plan_gait: {r.message}")
    return lat


def wait(fut, timeout: float):
    done = threading.Event()
    fut.add_done_callback(lambda _f: done.set())
    if not done.wait(timeout):
        raise RuntimeError(f"no answer within {timeout} s")
    return fut.result()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=50)
    ap.add_argument("--budget", type=float, default=120.0, help="the path search's budget_s")
    ap.add_argument("--domain", type=int, default=None, help="ROS domain (default: a free one)")
    ap.add_argument("--grid", type=int, default=None)
    ap.add_argument("--nice", type=int, default=None, help="planner_node's long_plan_nice (default: its own)")
    ap.add_argument("--during", type=float, default=30.0,
                    help="seconds of fast calls (at least), alone and during the search")
    args = ap.parse_args()
    os.environ["ROS_DOMAIN_ID"] = str(args.domain if args.domain is not None else free_domain(set()))
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    from rclpy.action import ActionClient

    from contact_planner_interfaces.action import PlanGaitLong
    from contact_planner_interfaces.srv import PlanGait

    log_dir = Path(tempfile.mkdtemp(prefix="bench_plan_latency-"))
    params = {"robots": "[hexapod]", **({"grid": args.grid} if args.grid else {}),
              **({"long_plan_nice": args.nice} if args.nice is not None else {})}
    proc = start("planner_node", params, dict(os.environ), log_dir / "planner_node.log")
    cl = Client()
    try:
        client = cl.node.create_client(PlanGait, "plan_gait")
        if not client.wait_for_service(timeout_sec=60):
            raise RuntimeError("planner_node did not come up")
        plan_until_ready(cl, client, "hexapod")
        alone = fast_calls(cl, client, args.calls, args.during)  # the same length of time: a fair sample

        action = ActionClient(cl.node, PlanGaitLong, "plan_gait_long")
        if not action.wait_for_server(timeout_sec=30):
            raise RuntimeError("no plan_gait_long action server")
        feedback: list = []
        goal = PlanGaitLong.Goal(robot="hexapod", direction="lateral", contact_switches=6, field_model="true",
                                 path="optimise", max_rotation=0.05, budget_s=args.budget)
        t_goal = time.monotonic()
        handle = wait(in_spin(cl.ex, action.send_goal_async, goal,
                              feedback_callback=lambda f: feedback.append(f.feedback)), 30)
        if not handle.accepted:
            raise RuntimeError("the long goal was rejected")
        result_fut = in_spin(cl.ex, handle.get_result_async)
        end = time.monotonic() + min(args.budget, 120)
        while not any(f.has_best for f in feedback) and time.monotonic() < end:
            time.sleep(0.1)
        t_during = time.monotonic() - t_goal
        during = fast_calls(cl, client, args.calls, args.during)
        still = not result_fut.done()
        best = max((f.best_along_bl for f in feedback if f.has_best), default=float("nan"))
        t_cancel = time.monotonic()
        in_spin(cl.ex, handle.cancel_goal_async)
        res = wait(result_fut, 60).result
        took = time.monotonic() - t_cancel

        print("/plan_gait (hexapod, lateral, 6 switches), warm calls, client round trip:")
        print(f"  {'':<34}{'alone':>10}{'during the search':>20}")
        print(f"  {'calls':<34}{len(alone):>10}{len(during):>20}")
        for name, q in (("p50", 50), ("p95", 95), ("max", 100)):
            print(f"  {name + ' (ms)':<34}{pct(alone, q) * 1e3:>10.1f}{pct(during, q) * 1e3:>20.1f}")
        print(f"  the search (budget {args.budget:.0f} s) ran from {t_during:.1f} s after its goal until the "
              f"cancel, {'still running' if still else 'ENDED'} when the fast calls were done")
        print(f"worker niceness {args.nice if args.nice is not None else 'default'}; load average "
              f"{os.getloadavg()[0]:.1f} (1 min) at the end")
        print(f"plan_gait_long cancel at {t_cancel - t_goal:.1f} s: result in {took:.2f} s, success {res.success}, "
              f"cancelled {res.cancelled}, best so far {res.dy_bl:+.3f} BL lateral ({res.dy_m:+.4f} m), "
              f"|rotation| {abs(res.dtheta_rad):.3f} rad (feedback best {best:.3f} BL, "
              f"{len(feedback)} feedback messages)")
        return 0 if still and pct(during, 95) < 0.050 else 1
    finally:
        cl.close()
        stop(proc)


if __name__ == "__main__":
    sys.exit(main())
