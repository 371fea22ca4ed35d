"""Beyond the paper: the true-model DP on fixed circles and the free-path gaits of the library, re-simulated.

Hexapod, K <= 6 switches, |rotation| <= 0.05 rad per cycle, a 4 s cycle inside
the joint limits and the servo speed limit (limits.admissibility).
- circles: planned now (true_model.TrueModelPlanner, exact ring closure), the
  DP's own time reported;
- free paths: the gaits stored under config/gaits (found by `plan --path
  optimise`, the CMA-ES search of path_search, 120 s per direction; the search
  is not re-run here), each re-simulated from its JSON (simulate.simulate_gait,
  as `simulate --gait FILE` does).
Values are BL per cycle along the requested direction, first cycle, start frame.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from contact_planner.core import limits
from contact_planner.core.direction import direction_weights
from contact_planner.core.gait import Gait, mujoco_tunings
from contact_planner.core.path import ShapePath
from contact_planner.core.robot import RobotModel
from contact_planner.model.simulate import simulate_gait
from contact_planner.planning.true_model import TrueModelPlanner
from contact_planner.solvers import se2_dp
from hexapod_driver.robot_file import config_dir

# the targets (BL per cycle), by case
TARGETS = {("circle 60", "lateral"): 0.308, ("circle 60", "forward"): 0.296,
           ("circle 90", "lateral"): 0.58, ("circle 90", "forward"): 0.42,
           ("free", "lateral"): 0.8, ("free", "forward"): 0.9,
           ("free, stable 0", "lateral"): 0.5, ("free, stable 0", "forward"): 0.6}


def gaits_dir() -> Path:
    return config_dir() / "gaits"


def replay(robot: RobotModel, gait: Gait) -> dict:
    """One simulated cycle of a stored gait: along the request, rotation, heading error, path limits."""
    sim = simulate_gait(robot, gait, cycles=1).info["cycle_single"]
    c = direction_weights(gait.direction)
    along = float(np.array([sim.dx_bl, sim.dy_bl]) @ c[:2])
    heading = math.degrees(math.atan2(sim.dy_bl, sim.dx_bl) - math.atan2(c[1], c[0]))
    adm = limits.admissibility(robot, gait.path, float(gait.notes.get("period_s", 4.0)), limit_margin_deg=0.0)
    return {"along_bl": along, "rotation_rad": float(sim.dtheta_rad),
            "direction_error_deg": (heading + 180) % 360 - 180,
            "recorded_bl": gait.notes.get("true_model", {}).get("along_bl"), "admissible": bool(adm["ok"]),
            "joint_deg": math.degrees(adm["max_joint_rad"]), "rate_rad_s": adm["max_rate_rad_s"],
            "speed_limit_rad_s": adm["speed_limit_rad_s"]}


def limit_sweep(robot: RobotModel, tp: TrueModelPlanner, radii_deg=(88, 100, 120)) -> list[dict]:
    """DP value (exact closure, table of tp) on centred circles up to and beyond the joint limit."""
    out = []
    for radius in radii_deg:
        path = ShapePath.circle(math.radians(radius), robot.gait_samples)
        table, _ = tp.table(path)
        row = {"radius_deg": radius, "inside_limits": bool(limits.admissibility(robot, path, 4.0, 0.0)["ok"])}
        for direction in ("lateral", "forward"):
            e = se2_dp.solve_front(table, direction_weights(direction), 6, bound=0.05)[6]
            row[direction] = e.value / robot.body_length
        out.append(row)
    return out


def beyond_the_paper(robot: RobotModel, folder: Path | None = None, log=print) -> tuple[list[str], dict]:
    """Markdown lines and a summary of the section (about 30 s with the segment tables cached)."""
    tp = TrueModelPlanner(robot)
    rows = []
    for radius in (60, 90):
        path = ShapePath.circle(math.radians(radius), robot.gait_samples)
        for direction in ("lateral", "forward"):
            plan = tp.plan(path, direction, 6, 0.05)
            rows.append({"case": f"circle {radius}", "direction": direction, "along_bl": plan.along_bl,
                         "rotation_rad": plan.simulated["dtheta_rad"],
                         "direction_error_deg": plan.direction_error_deg,
                         "source": f"planned now (DP and checks {plan.timings['dp_and_checks_s']:.1f} s)"})
            log(f"beyond the paper: circle {radius} {direction} {plan.along_bl:.3f} BL/cycle")
    folder = gaits_dir() if folder is None else Path(folder)
    for f in sorted(folder.glob(f"{robot.name}-*.json")) if folder.exists() else []:
        gait = Gait.load(f)
        case = str(gait.notes.get("case", f.stem))
        if not case.startswith("free"):
            continue  # the circles are planned above
        if mujoco_tunings(gait.notes.get("true_model")):
            continue  # tuned on MuJoCo rollouts: straight in physics, judged in the reality-gap section
        r = replay(robot, gait)
        found = gait.notes.get("found_by")
        rows.append({"case": case, "direction": gait.direction, **r,
                     "source": f"config/gaits/{f.name}" + (f" ({found})" if found else "")})
        log(f"beyond the paper: {case} {gait.direction} {r['along_bl']:.3f} BL/cycle ({f.name})")
    sweep = limit_sweep(robot, tp)
    lines = ["## Beyond the paper: planning on the true model", "",
             "Hexapod, at most 6 switches, |rotation| <= 0.05 rad per cycle, 4 s cycle inside the joint limits and "
             f"the servo speed limit ({robot.servo_speed_limit:.2f} rad/s: {robot.servo_no_load_rpm:.0f} rpm "
             f"no-load times the margin {robot.servo_speed_margin} of the robot YAML). Circles: planned now by the "
             "true-model DP (exact ring closure). Free paths: gaits of config/gaits found by the CMA-ES path "
             "search (not re-run here), re-simulated from their files as `simulate --gait FILE` does (the gaits "
             "tuned on MuJoCo rollouts, by `plan --refine` or the default repair's correction, are in the "
             "reality-gap section).", "",
             "| case | direction | target | simulated BL/cycle | rotation rad | direction error deg | source |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        target = TARGETS.get((r["case"], r["direction"]))
        met = "" if target is None else (f"{target} (met)" if r["along_bl"] >= target else f"{target} (missed)")
        lines.append(f"| {r['case']} | {r['direction']} | {met} | {r['along_bl']:.3f} | {r['rotation_rad']:+.4f} | "
                     f"{r['direction_error_deg']:+.2f} | {r['source']} |")
    lines += ["", "What binds: the joint limit. DP value (BL/cycle, K <= 6, |rotation| <= 0.05) on centred circles "
              "up to and beyond it:", "", "| radius deg | inside the limits | lateral | forward |", "|---|---|---|---|"]
    for r in sweep:
        lines.append(f"| {r['radius_deg']} | {'yes' if r['inside_limits'] else 'no'} | {r['lateral']:.3f} | "
                     f"{r['forward']:.3f} |")
    lines.append("")
    return lines, {"rows": rows, "limit_sweep": sweep}
