"""Issue 11's targets on the hexapod, measured: true-model DP on circles and CMA-ES free paths.

    python benchmarks/bench_true_targets.py [--budget 120] [--out FILE.json] [--skip-search]

Every number is one simulated cycle (segments.simulate_labels, step refined to
1e-4 BL) of the returned gait: K <= 6 switches, |rotation| <= 0.05 rad per
cycle, 4 s cycle within the joint limits and the servo speed limit
(path_search.admissibility), with and without `stable 0` (every stance
statically stable). The fast planner's constrained optimum on the same circle
is simulated alongside; gaits and paths go to --out.
"""

from __future__ import annotations

import argparse
import json
import math
import time

from contact_planner import path_search
from contact_planner.gait import robot_labels
from contact_planner.path import ShapePath
from contact_planner.planner import Planner
from contact_planner.request import PlanRequest
from contact_planner.segments import simulate_labels
from contact_planner.true_model import TrueModelPlanner


def row(name, plan, robot, t, adm=None):
    s = plan.simulated
    print(f"{name:34s} {plan.along_bl:7.3f} {s['dtheta_rad']:+8.4f} {plan.direction_error_deg:+7.2f} "
          f"{plan.stability['min_margin_m']:+8.4f} {plan.stability['stable_fraction']:6.2f} {t:7.1f}"
          + ("" if adm is None else f"  joint {math.degrees(adm['max_joint_rad']):.0f} deg, "
             f"{adm['max_rate_rad_s']:.2f}/{adm['speed_limit_rad_s']:.2f} rad/s"), flush=True)
    return {"name": name, **plan.to_dict(robot), "time_s": t}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--budget", type=float, default=120.0, help="path search seconds per case")
    ap.add_argument("--out", default="true_targets.json")
    ap.add_argument("--skip-search", action="store_true")
    args = ap.parse_args()
    fast = Planner("hexapod")
    robot = fast.robot
    tp = TrueModelPlanner(robot, steps=8)
    out = []
    print(f"{'case':34s} {'BL/cyc':>7s} {'rot rad':>8s} {'dir deg':>7s} {'margin m':>8s} {'stable':>6s} {'time s':>7s}")
    for direction in ("lateral", "forward"):
        for k_fast in (6,):
            g = fast.plan(PlanRequest(direction=direction, contact_switches=k_fast, max_rotation=0.05)).gait
            sim = simulate_labels(robot, g.path, robot.patterns, robot_labels(robot, g))
            along = sim["dy_bl"] if direction == "lateral" else sim["dx_bl"]
            print(f"{'fast planner circle 60, ' + direction:34s} {along:7.3f} {sim['dtheta_rad']:+8.4f}")
        for radius in (60, 90):
            path = ShapePath.circle(math.radians(radius), 48)
            for stable in (None, 0.0):
                t0 = time.perf_counter()
                plan = tp.plan(path, direction, 6, 0.05, stable=stable)
                name = f"true DP circle {radius}, {direction}" + (", stable 0" if stable is not None else "")
                out.append(row(name, plan, robot, time.perf_counter() - t0,
                               path_search.admissibility(robot, path)))
    if not args.skip_search:
        for direction in ("lateral", "forward"):
            for stable in (None, 0.0):
                t0 = time.perf_counter()
                res = path_search.search(robot, direction, 6, 0.05, stable=stable, budget_s=args.budget)
                plan = tp.plan(res["path"], direction, 6, 0.05, stable=stable)
                seed = tp.plan(res["seed_path"], direction, 6, 0.05, stable=stable)
                print(f"  (search: {res['evaluations']} paths in {res['search_s']:.0f} s, coarse "
                      f"{res['seed_coarse_bl']:.3f} -> {res['coarse_bl']:.3f}; seed circle at full resolution "
                      f"{seed.along_bl:.3f})")
                name = f"free path, {direction}" + (", stable 0" if stable is not None else "")
                d = row(name, plan, robot, time.perf_counter() - t0, res["admissibility"])
                d["path"] = plan.path.to_dict()
                d["search"] = {k: v for k, v in res.items() if k not in ("path", "seed_path")}
                out.append(d)
    with open(args.out, "w") as f:
        json.dump(out, f, indent=1, default=float)
    print(f"gaits and paths: {args.out}")


if __name__ == "__main__":
    main()
