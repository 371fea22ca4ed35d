"""MuJoCo world speed: physics steps per second and wall time per simulated cycle, against real time.

Hexapod and centipede, full and ideal worlds, a default gait's trajectory (4 s body motion, 0.4 s
switches). Each case runs `--repeat` times on one core (this process), side by side in one run; the
printed ratio is simulated time over wall time (the target for the hexapod: at least 20x). Also the
cost of checking one plan in MuJoCo (`rollout` of 5 cycles) next to planning it with the fast model.

    python benchmarks/bench_physics.py [--repeat 3] [--cycles 2]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

from contact_planner.core.gait import cycle_sequence  # noqa: E402
from contact_planner.execution.trajectory import sequence_trajectory  # noqa: E402
from contact_planner.physics.rollout import rollout  # noqa: E402
from contact_planner.planning.planner import Planner  # noqa: E402
from contact_planner.planning.request import PlanRequest  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--cycles", type=int, default=2)
    args = ap.parse_args()
    print(f"{'robot':<10} {'world':<6} {'sim s':>6} {'wall s (median)':>16} {'steps/s':>9} {'x real time':>12} "
          f"{'s per cycle':>12}")
    for name in ("hexapod", "centipede"):
        planner = Planner(name)
        request = PlanRequest(direction="lateral", contact_switches=6)
        planner.plan(request)  # builds or loads the atlas
        t0 = time.perf_counter()
        res = planner.plan(request)
        plan_s = time.perf_counter() - t0
        seq = cycle_sequence(res.gait, None, args.cycles)
        traj = sequence_trajectory(planner.robot, seq, 4.0, 0.4, 0.02)
        for ideal in (False, True):
            walls, run = [], None
            for _ in range(args.repeat):
                run = rollout(planner.robot, traj, ideal=ideal)
                walls.append(run.wall_s)
            assert run is not None
            wall = statistics.median(walls)
            sim_s = run.physics_steps * 1e-3
            world = "ideal" if ideal else "full"
            print(f"{name:<10} {world:<6} {sim_s:6.1f} {wall:16.2f} {run.physics_steps / wall:9.0f} "
                  f"{sim_s / wall:12.1f} {wall / args.cycles:12.2f}")
        t0 = time.perf_counter()
        rollout(planner.robot, sequence_trajectory(planner.robot, cycle_sequence(res.gait, None, 5), 4.0, 0.4, 0.02))
        verify_s = time.perf_counter() - t0
        print(f"{name:<10} plan (fast model, warm atlas) {plan_s:.3f} s; verify 5 cycles in MuJoCo {verify_s:.2f} s "
              f"({verify_s / max(plan_s, 1e-9):.1f}x the plan's time)")


if __name__ == "__main__":
    main()
