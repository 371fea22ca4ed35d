"""Issue 11's targets on the hexapod, measured: true-model DP on circles and free paths.

    python benchmarks/bench_true_targets.py [--budget 120] [--gaits DIR] [--skip-search] [--cases LIST]
    python benchmarks/bench_true_targets.py --paths FILE [--refine S]
    python benchmarks/bench_true_targets.py --replay config/gaits
    python benchmarks/bench_true_targets.py --limits

Every number is one simulated cycle (path_elements.simulate_labels, step refined to
1e-4 BL) of the returned gait: K <= 6 switches, |rotation| <= 0.05 rad per
cycle, 4 s cycle within the joint limits and the servo speed limit of the
robot YAML (limits.admissibility), with and without `stable 0` (every
stance statically stable), next to the issue's target. A free case is
path_refine.optimise within --budget seconds (CMA-ES search, then refinement
with the contacts fixed); --cases runs only the named free cases ("free|forward",
"free, stable 0|lateral", comma-separated). --gaits DIR writes each
case's gait (what `simulate --gait FILE` replays); --paths FILE plans the free
cases on given paths (JSON {"<case>|<direction>": {"path": path dict,
"found_by": how}}) instead of searching, refined for --refine S seconds;
--replay DIR re-simulates stored gaits (simulate.simulate_gait); --limits
prints the DP value on circles up to and beyond the joint limit and at more
switches (what binds).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

from contact_planner.core import limits
from contact_planner.core.direction import direction_weights
from contact_planner.core.gait import Gait
from contact_planner.core.path import ShapePath
from contact_planner.model import loads
from contact_planner.planning import path_refine
from contact_planner.planning.planner import Planner
from contact_planner.planning.true_dispatch import plan_gait
from contact_planner.planning.true_model import TrueModelPlanner
from contact_planner.reports.true_model_report import TARGETS, limit_sweep, replay
from contact_planner.solvers import se2_dp

HEAD = (f"{'case':22s} {'direction':9s} {'target':>6s} {'BL/cyc':>7s} {'met':>4s} {'rot rad':>8s} {'dir deg':>7s} "
        f"{'margin m':>8s} {'time s':>7s}  path")


def row(case, direction, plan, t, robot, period_s=4.0):
    s = plan.simulated
    target = TARGETS.get((case, direction))
    adm = limits.admissibility(robot, plan.path, period_s, limit_margin_deg=0.0)
    met = "" if target is None else ("yes" if plan.along_bl >= target else "no")
    print(f"{case:22s} {direction:9s} {target or 0:6.3f} {plan.along_bl:7.3f} {met:>4s} {s['dtheta_rad']:+8.4f} "
          f"{plan.direction_error_deg:+7.2f} {plan.stability['min_margin_m']:+8.4f} {t:7.1f}  "
          f"{plan.path.describe()}; joint {math.degrees(adm['max_joint_rad']):.1f} deg, "
          f"{adm['max_rate_rad_s']:.2f}/{adm['speed_limit_rad_s']:.2f} rad/s", flush=True)


def save(tp, plan, case, gaits, t, found_by=""):
    if not gaits:
        return
    g = plan_gait(tp, plan, solver="se2_dp" + ("+slsqp" if case.startswith("free") else ""), solve_time_s=t)
    g.notes.update({"case": case, "period_s": 4.0, "max_rotation": 0.05, "switches": 6})
    if found_by:
        g.notes["found_by"] = found_by
    name = case.replace(",", "").replace(" ", "-")
    Path(gaits).mkdir(parents=True, exist_ok=True)
    g.save(Path(gaits) / f"{tp.robot.name}-{plan.direction}-{name}.json")


def cmd_replay(robot, folder):
    print(f"{'file':44s} {'target':>6s} {'BL/cyc':>7s} {'recorded':>8s} {'rot rad':>8s} {'dir deg':>7s} limits")
    for f in sorted(Path(folder).glob(f"{robot.name}-*.json")):
        g = Gait.load(f)
        r = replay(robot, g)
        target = TARGETS.get((str(g.notes.get("case")), g.direction))
        print(f"{f.name:44s} {target or 0:6.3f} {r['along_bl']:7.3f} {r['recorded_bl'] or float('nan'):8.3f} "
              f"{r['rotation_rad']:+8.4f} {r['direction_error_deg']:+7.2f} joint {r['joint_deg']:.1f} deg, "
              f"{r['rate_rad_s']:.2f}/{r['speed_limit_rad_s']:.2f} rad/s, {'inside' if r['admissible'] else 'OUTSIDE'}")


def cmd_limits(robot, tp):
    print("DP value (BL/cycle, exact closure, |rotation| <= 0.05) on centred circles, K = 6:")
    for r in limit_sweep(robot, tp, (60, 75, 88, 100, 120, 150)):
        print(f"  radius {r['radius_deg']:3d} deg ({'inside' if r['inside_limits'] else 'beyond'} the joint limit): "
              f"lateral {r['lateral']:.3f}, forward {r['forward']:.3f}")
    path = ShapePath.circle(math.radians(88), robot.gait_samples)
    table, _ = tp.table(path)
    for direction in ("lateral", "forward"):
        front = se2_dp.solve_front(table, direction_weights(direction), 12, bound=0.05)
        free = se2_dp.solve_front(table, direction_weights(direction), 6, bound=None)[6]
        allowed = loads.stable_mask(robot, path, 0.0)
        st = se2_dp.solve_front(table, direction_weights(direction), 6, bound=0.05, allowed=allowed)[6]
        print(f"  circle 88 {direction}: K = 6 {front[6].value / robot.body_length:.3f}, K = 8 "
              f"{front[8].value / robot.body_length:.3f}, K = 12 {front[12].value / robot.body_length:.3f}; "
              f"K = 6 without the rotation bound {free.value / robot.body_length:.3f}; K = 6 stable 0 "
              f"{st.value / robot.body_length:.3f} ({allowed.mean():.0%} of pattern-segments stable, "
              f"{(allowed.sum(0) > 0).all()} every segment has one)")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--budget", type=float, default=120.0,
                    help="seconds per free case: CMA-ES search and refinement (path_refine.optimise)")
    ap.add_argument("--refine", type=float, default=0.0, help="with --paths: refine each given path this long (s)")
    ap.add_argument("--gaits", default="", help="write each case's gait JSON to this folder")
    ap.add_argument("--paths", default="", help="plan the free cases on these paths instead of searching")
    ap.add_argument("--skip-search", action="store_true")
    ap.add_argument("--cases", default="", help="only these free cases, e.g. 'free|forward,free, stable 0|lateral' "
                    "(no circles)")
    ap.add_argument("--replay", default="", help="re-simulate the gaits of this folder and stop")
    ap.add_argument("--limits", action="store_true", help="what binds: circles beyond the joint limit, more K")
    args = ap.parse_args()
    robot = Planner("hexapod").robot
    tp = TrueModelPlanner(robot, steps=8)
    if args.replay:
        cmd_replay(robot, args.replay)
        return
    if args.limits:
        cmd_limits(robot, tp)
        return
    only = {c.strip() for c in args.cases.split(",") if c.strip()} if args.cases else None
    if only:  # "free, stable 0|lateral" contains a comma: rejoin the pieces that are not cases
        only = set(args.cases.replace("free, stable 0", "free; stable 0").split(","))
        only = {c.strip().replace("free; stable 0", "free, stable 0") for c in only}
    print(HEAD)
    for direction in ("lateral", "forward") if not only else ():
        for radius in (60, 90):
            path = ShapePath.circle(math.radians(radius), 48)
            t0 = time.perf_counter()
            plan = tp.plan(path, direction, 6, 0.05)
            t = time.perf_counter() - t0
            row(f"circle {radius}", direction, plan, t, robot)
            save(tp, plan, f"circle {radius}", args.gaits, t)
    if args.skip_search:
        return
    given = json.loads(Path(args.paths).read_text()) if args.paths else {}
    for direction in ("lateral", "forward"):
        for stable in (None, 0.0):
            case = "free" + (", stable 0" if stable is not None else "")
            if only and f"{case}|{direction}" not in only:
                continue
            t0 = time.perf_counter()
            if given:
                entry = given[f"{case}|{direction}"]
                path = ShapePath.from_dict(entry.get("path", entry))
                note = f"given path: {entry.get('found_by', 'no origin given')}"
                plan = tp.plan(path, direction, 6, 0.05, stable=stable)
                if args.refine > 0:
                    start = plan.along_bl
                    plan, rep = path_refine.refine(tp, plan, stable=stable, budget_s=args.refine)
                    note += (f"; refined {start:.3f} -> {plan.along_bl:.3f} in {rep['refine_s']:.0f} s "
                             f"({len(rep['rounds']) - 1} rounds, {rep['harmonics']} harmonics)")
            else:
                plan, rep = path_refine.optimise(tp, direction, 6, 0.05, stable=stable, budget_s=args.budget)
                arms = "; ".join(
                    f"arm {i + 1} ({a['seed']}): "
                    + (f"CMA-ES {a['evaluations']} paths in {a['search_s']:.0f} s, " if "evaluations" in a else "")
                    + f"planned {a.get('found_full_bl', a['seed_full_bl']):.3f}, refined {a['along_bl']:.3f} in "
                    f"{a.get('refine', {}).get('refine_s', 0.0):.0f} s"
                    for i, a in enumerate(rep["arms"]))
                more = rep.get("refine_more", {})
                note = (f"path_refine.optimise, {args.budget:.0f} s: {arms}; arm {rep['arm'] + 1} refined on to "
                        f"{plan.along_bl:.3f} in {more.get('refine_s', 0.0):.0f} s")
            t = time.perf_counter() - t0
            row(case, direction, plan, t, robot)
            print(f"  ({note})")
            save(tp, plan, case, args.gaits, t, note)


if __name__ == "__main__":
    main()
