"""Simulator speed: simulated cycles per second for the hexapod and the centipede, and the cost
of one cycle against the number of legs (chains of 2..8 segments, one leg pair each).

    python benchmarks/bench_simulate.py [--steps 8]
"""

from __future__ import annotations

import argparse
import copy
import time

import numpy as np
import yaml

from contact_planner.core.gait import make_gait
from contact_planner.core.robot import robot_from_dict
from contact_planner.model.simulate import cycle_steps, simulate_gait
from contact_planner.planning.gains import default_path
from contact_planner.planning.planner import Planner
from contact_planner.planning.request import PlanRequest
from hexapod_driver.robot_file import resolve_robot_path


def timed(fn, repeat=3):
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=8, help="steps per path segment")
    args = ap.parse_args()
    for name in ("hexapod", "centipede"):
        p = Planner(name)
        g = p.plan(PlanRequest(direction="lateral", contact_switches=4)).gait
        t = timed(lambda p=p, g=g: simulate_gait(p.robot, g, cycles=5, steps_per_segment=args.steps))
        n = g.samples * args.steps
        print(f"{name}: 5 cycles ({n} steps per cycle, step check included) in {t * 1e3:.0f} ms -> "
              f"{5 / t:.1f} simulated cycles/s")
    base = yaml.safe_load(resolve_robot_path("centipede").read_text())
    print("legs  patterns  one cycle (ms)  per step (us)")
    for segs in (2, 3, 4, 6, 8):
        d = copy.deepcopy(base)
        d["name"] = f"chain{segs}"
        d["body"]["segments"] = segs
        d["legs"] = [{"name": f"{s}{i}", "segment": i, "side": side} for i in range(1, segs + 1)
                     for s, side in (("L", "left"), ("R", "right"))]
        d["contacts"] = {"min_stance": max(2, segs), "max_stance": 2 * segs, "exclude_unilateral": True}
        d["shape"]["basis"] = "joints" if segs == 3 else "travelling_wave"
        if segs == 2:
            d["shape"]["basis"] = "travelling_wave"
        robot = robot_from_dict(d)
        m, k = 48, args.steps
        rng = np.random.default_rng(0)
        labels = rng.integers(0, len(robot.patterns), m)
        gait = make_gait(robot, "lateral", "potential", default_path(robot, m), np.zeros((len(robot.patterns), m, 3)),
                         labels, 0.0, "random", 0.0)
        t = timed(lambda robot=robot, gait=gait, k=k: cycle_steps(robot, gait, k))
        print(f"{2 * segs:>4}  {len(robot.patterns):>8}  {t * 1e3:>14.1f}  {t / (m * k) * 1e6:>13.1f}")


if __name__ == "__main__":
    main()
