"""True-model DP speed and value, side by side with the fast planner (hexapod, default circle).

    python benchmarks/bench_true_dp.py [--samples 48] [--steps 8] [--kmax 6] [--bound 0.05] [--radius-deg R]

Prints: the segment table's build time (all patterns x segments on the full
simulator core), the DP time for the whole front K = 0..Kmax in each closure
mode, in one run: "exact" (the default: label passes and a bound on the start
patterns), "states" (the start pattern in the state, the reference the exact
mode must equal), "label" (the start carried as a label: not exact) and
"hybrid"; exact - states over the front (zero when the headings sit on the
bins, as the tests check; off the bins the bins decide which paths compete in
either mode, so they can differ by a bin's effect either way); and per K the
true-model values (BL per cycle, rotation) next to the fast planner's
constrained optimum evaluated on the same table; and the plan's own solve (per
cycle: only the at-most-Kmax entry made exact) in the exact and states modes.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from contact_planner.core import se2
from contact_planner.core.direction import direction_weights
from contact_planner.core.path import ShapePath
from contact_planner.model import path_elements
from contact_planner.planning.planner import Planner
from contact_planner.planning.request import PlanRequest
from contact_planner.solvers import se2_dp


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=48)
    ap.add_argument("--steps", type=int, default=8, help="steps per segment of the table")
    ap.add_argument("--kmax", type=int, default=6)
    ap.add_argument("--bound", type=float, default=0.05, help="|rotation| per cycle (rad)")
    ap.add_argument("--radius-deg", type=float, default=None)
    ap.add_argument("--directions", default="lateral,forward")
    ap.add_argument("--skip-states", action="store_true", help="without the slow start-in-state reference")
    args = ap.parse_args()
    planner = Planner("hexapod")
    robot = planner.robot
    radius = robot.gait_radius if args.radius_deg is None else math.radians(args.radius_deg)
    path = ShapePath.circle(radius, args.samples)
    t0 = time.perf_counter()
    table = path_elements.segment_table(robot, path, steps=args.steps)
    t_table = time.perf_counter() - t0
    bl = robot.body_length
    print(f"hexapod: {len(robot.patterns)} patterns, M = {args.samples}, radius {math.degrees(radius):.0f} deg, "
          f"{args.steps} steps per segment; segment table in {t_table:.2f} s")
    for direction in args.directions.split(","):
        c = direction_weights(direction)
        fronts, times = {}, {}
        for mode in ("exact", "states", "label", "hybrid"):
            if mode == "states" and args.skip_states:
                continue
            t0 = time.perf_counter()
            fronts[mode] = se2_dp.solve_front(table, c, args.kmax, bound=args.bound, closure=mode)
            times[mode] = time.perf_counter() - t0
        lab_front, hyb_front, ex_front = fronts["label"], fronts["hybrid"], fronts["exact"]
        passes = ex_front[0].info.get("passes", 0)
        d = [(e.value - r.value) / bl for e, r in zip(ex_front, fronts.get("states", []), strict=False)
             if np.isfinite(r.value)]
        diff = f"{min(d):+.1e} .. {max(d):+.1e}" if d else "n/a"
        print(f"\n{direction}: DP front K = 0..{args.kmax}, |rotation| <= {args.bound} rad, M = {args.samples}: "
              + ", ".join(f"{m} {t:.2f} s" for m, t in times.items())
              + f"; exact used {passes} label passes; exact - states over the front {diff} BL")
        solves = {}
        for mode in ("exact", "states"):
            if mode == "states" and args.skip_states:
                continue
            t0 = time.perf_counter()
            sol = se2_dp.solve(table, direction, args.kmax, args.bound, closure=mode)
            solves[mode] = (time.perf_counter() - t0, sol.objective / bl)
        print(f"the plan's solve (per cycle, at most {args.kmax} switches: only that entry made exact): "
              + ", ".join(f"{m} {t:.2f} s ({v:.4f} BL)" for m, (t, v) in solves.items()))
        print(" K  fast(pred -> true)        exact (BL, rad)           label (BL, rad)  hybrid (BL, rad)  label bound")
        for k in range(2, args.kmax + 1):
            try:
                fast = planner.plan(PlanRequest(direction=direction, contact_switches=k, samples=args.samples,
                                                max_rotation=args.bound)).gait
                idx = fast_labels(robot, fast)
                end = se2.compose_labels(table, idx)
                fast_txt = f"{fast.objective / bl:6.3f} -> {end[:2] @ c[:2] / bl:6.3f} ({end[2]:+.3f})"
            except ValueError as exc:
                fast_txt = f"({exc})"[:24]
            le = lab_front[k]
            ee = ex_front[k]
            ex_txt = f"{ee.value / bl:6.3f} ({ee.end[2]:+.3f})" if ee and ee.labels is not None else "  -"
            lab_txt = f"{le.value / bl:6.3f} ({le.end[2]:+.3f})" if le.labels is not None else "  -"
            he = hyb_front[k]
            hyb_txt = f"{he.value / bl:6.3f} ({he.end[2]:+.3f})" if he.labels is not None else "  -"
            bound_txt = f"{le.info.get('closure_free_bound', np.nan) / bl:6.3f}" if le.labels is not None else ""
            print(f"{k:2d}  {fast_txt:24s}  {ex_txt:24s}  {lab_txt:16s} {hyb_txt:16s}  {bound_txt}")


def fast_labels(robot, gait) -> np.ndarray:
    from contact_planner.core.gait import robot_labels

    return robot_labels(robot, gait)


if __name__ == "__main__":
    main()
