"""The reality gap: gaits on the quasi-static model against the MuJoCo world, per cycle.

For each case (a label, the robot, the executed cycles and their timing): the quasi-static simulation
of the cycles (simulate.simulate_gait), the MuJoCo rollout of their joint set-points (the full
rigid-body world) and the idealised MuJoCo world (level body, equal prescribed loads), each as the
mean cycle in the start frame: along the request and off its axis (BL), rotation (rad); for the full
world also the largest tilt (deg), the share of time a lifted foot carries load, and tipping. The
ideal column shows which assumption costs what: full vs ideal is who carries the weight, tipping and
inertia; ideal vs quasi-static is inertia and servo lag at the gait's speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from contact_planner.core.direction import direction_weights
from contact_planner.core.displacement import Displacement
from contact_planner.core.gait import Gait, cycle_sequence
from contact_planner.core.robot import RobotModel
from contact_planner.execution.trajectory import sequence_trajectory
from contact_planner.model.simulate import simulate_gait
from contact_planner.physics.rollout import rollout
from contact_planner.planning.request import PlanRequest


@dataclass
class GapCase:
    label: str
    robot: RobotModel
    gaits: list[Gait]  # the executed cycles (gait.cycle_sequence)
    direction: str
    cycle_period_s: float = 4.0
    switch_duration_s: float = 0.4
    source: str = ""


def _along(d: Displacement, direction: str) -> tuple[float, float]:
    """(along the request, off its axis) in BL; a turn request: (rotation, planar travel)."""
    w = direction_weights(direction)
    if not np.any(w[:2]):
        return float(d.dtheta_rad), math.hypot(d.dx_bl, d.dy_bl)
    u = w[:2] / np.linalg.norm(w[:2])
    return float(d.dx_bl * u[0] + d.dy_bl * u[1]), float(-d.dx_bl * u[1] + d.dy_bl * u[0])


def measure(case: GapCase) -> dict:
    """One row: quasi-static, MuJoCo and ideal MuJoCo mean cycles, tilt, lifted-foot loading, tipping."""
    qs = simulate_gait(case.robot, case.gaits).per_cycle
    traj = sequence_trajectory(case.robot, case.gaits, case.cycle_period_s, case.switch_duration_s)
    full = rollout(case.robot, traj)
    ideal = rollout(case.robot, traj, ideal=True)
    row: dict = {"case": case.label, "robot": case.robot.name, "direction": case.direction, "source": case.source,
                 "cycles": len(case.gaits)}
    for key, d in (("quasistatic", qs), ("mujoco", full.per_cycle), ("ideal", ideal.per_cycle)):
        a, off = _along(d, case.direction)
        row[key] = {"along_bl": a, "off_axis_bl": off, "rotation_rad": float(d.dtheta_rad)}
    row["max_tilt_deg"] = full.max_tilt_deg
    row["lifted_loaded_share"] = float(np.mean([c.lifted_loaded_share for c in full.cycles]))
    row["tipped"] = full.tipped
    return row


def gait_file_cases(robot: RobotModel, folder: Path, cycles: int = 5) -> list[GapCase]:
    """The stored gaits of `robot` in `folder`, each run `cycles` times at its own period."""
    out = []
    for f in sorted(folder.glob(f"{robot.name}-*.json")):
        g = Gait.load(f)
        period = float(g.notes.get("period_s", 4.0))
        out.append(GapCase(f"{g.notes.get('case', f.stem)}", robot, cycle_sequence(g, None, cycles), g.direction,
                           period, source=f"config/gaits/{f.name}"))
    return out


def markdown(rows: list[dict]) -> list[str]:
    """The table: per case quasi-static | MuJoCo | ideal MuJoCo (along, off-axis BL, rotation rad), tilt."""
    lines = ["| robot | case | direction | quasi-static along / off / rot | MuJoCo along / off / rot | "
             "ideal MuJoCo along / off / rot | max tilt deg | lifted foot loaded | source |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        cells = [f"{r[k]['along_bl']:+.3f} / {r[k]['off_axis_bl']:+.3f} / {r[k]['rotation_rad']:+.3f}"
                 for k in ("quasistatic", "mujoco", "ideal")]
        tip = " (tipped)" if r["tipped"] else ""
        lines.append(f"| {r['robot']} | {r['case']} | {r['direction']} | {cells[0]} | {cells[1]} | {cells[2]} | "
                     f"{r['max_tilt_deg']:.1f}{tip} | {100 * r['lifted_loaded_share']:.0f} % | {r['source']} |")
    return lines


def paper_cases(planners: dict, cycles: int = 5) -> list[GapCase]:
    """The paper's gaits on the fast model: hexapod forward and the lateral pair (A B B A ...), centipede
    lateral; 6 switches, the robots' default circles, 4 s cycles. `planners`: robot name -> Planner."""
    out = []
    for name, direction, pair in (("hexapod", "forward", False), ("hexapod", "lateral", True),
                                  ("centipede", "lateral", False)):
        if name not in planners:
            continue
        pl = planners[name]
        res = pl.plan(PlanRequest(direction=direction, contact_switches=6, pair=pair))
        n = 4 if pair else cycles
        label = f"paper {direction}{' pair' if pair else ''}, K 6"
        out.append(GapCase(label, pl.robot, cycle_sequence(res.gait, res.partner, n), direction,
                           source="planned now (fast model)"))
    return out


def reality_gap_section(planners: dict, gaits_folder: Path | None, log=print) -> tuple[list[str], list[dict]]:
    """Markdown lines and rows of `reproduce`'s reality-gap section (about a minute on this machine)."""
    cases = paper_cases(planners)
    if gaits_folder is not None and "hexapod" in planners and gaits_folder.exists():
        cases += gait_file_cases(planners["hexapod"].robot, gaits_folder)
    rows = []
    for c in cases:
        rows.append(measure(c))
        r = rows[-1]
        log(f"reality gap: {c.robot.name} {c.label} {c.direction}: quasi-static {r['quasistatic']['along_bl']:+.3f}, "
            f"MuJoCo {r['mujoco']['along_bl']:+.3f} BL/cycle, tilt {r['max_tilt_deg']:.1f} deg")
    lines = ["## The reality gap: quasi-static model against the MuJoCo world", "",
             "Each gait's joint set-points (4 s of body motion per cycle plus 0.4 s per switch, or the gait's own "
             "period) played through the MuJoCo world generated from the robot YAML (`simulate --engine mujoco`), "
             "beside the planner's quasi-static simulation of the same cycles and the idealised MuJoCo world "
             "(level body, equal prescribed loads: the planner's assumptions). Mean cycle in the start frame, "
             "5 cycles from rest (the pair: 4, A B B A); along the request, off its axis (BL) and rotation (rad). "
             "A tilt over 5 deg is tipping; 'lifted foot loaded' is the share of the time a foot commanded up "
             "carries more than 2 % of the weight.", "", *markdown(rows), ""]
    return lines, rows
