"""Reproduction of the paper's results: plan, predict, simulate, compare; report.md and figures.

Studies: hexapod forward, hexapod lateral (sidewinding), centipede lateral, for
N0 = 2..6 switches. For each gait (planned with the potential model): the
prediction of the potential model and of the line-integral model, the full
simulation, the simulation without world rotation (linearised reconstruction
with the true body velocities), and the pair (gait then partner). Error along
the direction of travel is attributed to the curl-free approximation
(potential vs line), the linearisation of the connection (line vs simulation
without rotation) and the rotation during the cycle (the rest). `reproduce`
runs the named steps: study (per robot and direction), paper_checks,
centipede_hypothesis, robustness_study, make_figures, report_markdown, and
beyond.beyond_the_paper (true-model DP on circles, the library's free-path
gaits re-simulated, the DP value up to and beyond the joint limit).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from contact_planner.core import gait as gm
from contact_planner.core.direction import direction_weights
from contact_planner.core.displacement import Displacement
from contact_planner.model.simulate import cycle_steps, simulate_gait, simulate_noisy
from contact_planner.planning.planner import Planner
from contact_planner.planning.request import PlanRequest
from contact_planner.reports import figures
from contact_planner.reports.true_model_report import beyond_the_paper, gaits_dir

PAIR_CYCLES = 4  # one executed pair sequence: gait, partner, partner, gait


def _along(d: Displacement, direction: str) -> float:
    return d.along(direction_weights(direction))


def _pred(planner: Planner, gait, field: str) -> Displacement:
    disp = planner.displacements(gait.path, field)
    return gm.predicted_displacement(disp, gm.robot_labels(planner.robot, gait), planner.robot.body_length)


def study(planner: Planner, direction: str, n0s=range(2, 7), cycles: int = 5) -> dict:
    """Per N0: predictions, the single gait simulated (`cycles`), without rotation, and the executed pair."""
    rows = []
    robot = planner.robot
    for k in n0s:
        res = planner.plan(PlanRequest(direction=direction, contact_switches=k, pair=(direction != "turn"),
                                       cycles=PAIR_CYCLES))
        g = res.gait
        sim = simulate_gait(robot, g, cycles=cycles)
        norot_steps = cycle_steps(robot, g, sim.steps_per_segment, rotate=False)[0]
        x, y, th = norot_steps.sum(0)
        norot = Displacement.from_pose(x, y, th, robot.body_length)
        pair = simulate_gait(robot, res.sequence, steps_per_segment=sim.steps_per_segment) if res.partner else None
        rows.append({
            "n0": k, "switches_used": len(g.switch_indices), "gait": g, "partner": res.partner,
            "sequence": res.sequence,
            "potential": _pred(planner, g, "potential"), "line": _pred(planner, g, "line"),
            "simulated": sim.info["cycle_single"], "simulated_mean": sim.per_cycle, "norot": norot,
            "pair": pair.per_cycle if pair else None, "pair_kind": res.pair_kind,
            "steps": sim.steps_per_segment, "convergence_bl": sim.convergence_bl, "sim": sim, "pair_sim": pair,
        })
    return {"robot": robot.name, "direction": direction, "rows": rows, "body_length": robot.body_length}


def _fmt(d: Displacement | None) -> str:
    if d is None:
        return "-"
    return f"{d.dx_bl:+.3f}, {d.dy_bl:+.3f}, {d.dtheta_rad:+.3f}"


def _table(st: dict) -> list[str]:
    lines = [f"### {st['robot']} {st['direction']}", "",
             "(dx BL, dy BL, dtheta rad) per cycle; pair = the executed sequence gait, partner, partner, gait, "
             "mean per cycle",
             "",
             "| N0 | potential model | line model | simulated | simulated, no rotation | pair (simulated) |",
             "|---|---|---|---|---|---|"]
    for r in st["rows"]:
        lines.append(f"| {r['n0']} | {_fmt(r['potential'])} | {_fmt(r['line'])} | {_fmt(r['simulated'])} | "
                     f"{_fmt(r['norot'])} | {_fmt(r['pair'])} |")
    lines += ["", "Error along the direction of travel (BL/cyc or rad/cyc), attributed:", "",
              "| N0 | potential - simulated | curl-free (potential - line) | linearisation (line - no rotation) "
              "| rotation (no rotation - simulated) |", "|---|---|---|---|---|"]
    d = st["direction"]
    for r in st["rows"]:
        p, li, nr, s = (_along(r[k], d) for k in ("potential", "line", "norot", "simulated"))
        lines.append(f"| {r['n0']} | {p - s:+.4f} | {p - li:+.4f} | {li - nr:+.4f} | {nr - s:+.4f} |")
    lines.append("")
    return lines


def paper_checks(studies: list[dict], cycles: int) -> list[tuple[str, bool, str]]:
    """The paper's claims checked on the simulated studies (name, pass, detail)."""
    hf, hl, _ = studies
    checks = []
    for st in (hf, hl):
        vals = [_along(r["simulated"], st["direction"]) for r in st["rows"]]
        ok = all(0.05 <= v <= 0.4 for v in vals)
        checks.append((f"{st['robot']} {st['direction']}: simulated BL/cyc along the direction within 0.05..0.4",
                       ok, ", ".join(f"{v:.3f}" for v in vals)))
    # as run in the experiments: the single gait for `cycles` cycles, the pair as executed (A B B A);
    # both as mean per cycle in the start pose's frame (first-cycle values shown beside them)
    ratios = []
    for r in hf["rows"]:
        single = abs(r["simulated_mean"].dy_bl) + abs(r["simulated_mean"].dtheta_rad)
        first = abs(r["simulated"].dy_bl) + abs(r["simulated"].dtheta_rad)
        pair = abs(r["pair"].dy_bl) + abs(r["pair"].dtheta_rad)
        ratios.append((r["n0"], single, first, pair))
    # gaits that do not turn are their own mirror partners (the pair is the gait twice): judged on the others
    turning = [x for x in ratios if x[1] > 0.05]
    ok = bool(turning) and all(x[1] >= 10 * x[3] for x in turning)
    checks.append((f"hexapod forward: |dy| + |dtheta| per cycle of the paired gait (ABBA, {PAIR_CYCLES} cycles) at "
                   f"least 10x below the single gait ({cycles} cycles), for the single gaits that drift or turn "
                   f"(> 0.05)", ok,
                   "; ".join(f"N0={n}: single {a:.4f} (first cycle {b:.4f}), pair {c:.4f}"
                             for n, a, b, c in ratios)))
    rot = [(r["n0"], abs(r["simulated"].dtheta_rad), abs(r["pair"].dtheta_rad)) for r in hl["rows"]]
    ok = all(b * 10 <= a for _, a, b in rot if a > 1e-3)
    checks.append(("hexapod lateral: net rotation of the rotation-cancelling pair at least 10x below the single gait",
                   ok, "; ".join(f"N0={n}: {a:.4f} vs {b:.2e}" for n, a, b in rot)))
    return checks


def centipede_hypothesis(studies: list[dict]) -> tuple[dict, str]:
    """Is the centipede's best sideways BL/cyc below the hexapod's? (the paper's hypothesis)"""
    _, hl, cl = studies

    def best(st):
        return max(st["rows"], key=lambda r: _along(r["simulated"], st["direction"]))

    hb, cb = best(hl), best(cl)
    hv, cv = _along(hb["simulated"], "lateral"), _along(cb["simulated"], "lateral")
    text = (f"the paper's hypothesis that the centipede's sideways BL/cyc is below the hexapod's is "
            f"{'supported' if cv < hv else 'NOT supported'} by this model: best simulated lateral "
            f"centipede {cv:.3f} BL/cyc (N0={cb['n0']}), hexapod {hv:.3f} (N0={hb['n0']})")
    return {"supported": bool(cv < hv), "centipede": cv, "hexapod": hv}, text


def robustness_study(hexa: Planner, noise: float, trials: int, k: int = 4) -> dict:
    """Nominal optimum against the planner's robust optimum, both under execution noise (seeded)."""
    nominal = hexa.plan(PlanRequest(direction="lateral", contact_switches=k)).gait
    robust = hexa.plan(PlanRequest(direction="lateral", contact_switches=k, contact_noise=noise)).gait
    sim_n = simulate_noisy(hexa.robot, nominal, noise, trials, cycles=2, seed=1)
    sim_r = simulate_noisy(hexa.robot, robust, noise, trials, cycles=2, seed=1)
    return {"p": noise, "trials": trials, "n0": k, "nominal": sim_n, "robust": sim_r,
            "pays": sim_r["mean"].dy_bl > sim_n["mean"].dy_bl}


def make_figures(out: Path, hexa: Planner, studies: list[dict]) -> dict[str, Path]:
    hf, hl, _ = studies
    figs = {}
    lat6 = hl["rows"][-1]["gait"]
    pat = int(np.bincount(gm.robot_labels(hexa.robot, lat6)).argmax())
    a = hexa.atlas
    grad = np.stack(np.gradient(a.P[pat, :, :, 0], a.ax1, a.ax2), -1)
    figs["connection_field"] = figures.connection_field(
        out / "connection_field.png", a.ax1, a.ax2, a.A[pat, :, :, 0, :], grad, a.P[pat, :, :, 0],
        f"hexapod, stance {' '.join(hexa.robot.pattern_names(pat))}: share left out by the potential "
        f"{a.residual[pat, 0]:.0%}")
    panels = []
    for st in studies:
        r = st["rows"][-1]
        g = r["gait"]
        panels.append({"shapes": g.shapes(), "arcs": g.arcs(), "switch_indices": g.switch_indices,
                       "title": f"{st['robot']} {st['direction']} N0={r['n0']}"})
    figs["gaits"] = figures.gait_on_shape_space(out / "gaits_shape_space.png", panels)
    series = {}
    for st in studies:
        d = st["direction"]
        s = {"n0": [r["n0"] for r in st["rows"]]}
        for key in ("potential", "line", "simulated", "pair"):
            s[key] = [_along(r[key], d) for r in st["rows"]]
        series[f"{st['robot']} {d}"] = s
    figs["displacement"] = figures.displacement_vs_switches(out / "displacement_vs_n0.png", series)
    tracks = []
    for st, label in ((hl, "hexapod lateral N0=6"), (hf, "hexapod forward N0=6")):
        r = st["rows"][-1]
        for sim, what in ((r["sim"], "single"), (r["pair_sim"], "gait, partner, partner, gait")):
            if sim is not None:
                tracks.append({"pose": sim.pose, "body_length": st["body_length"], "label": f"{label}, {what}",
                               "cycle_ends": np.arange(0, len(sim.pose), sim.info["steps_per_cycle"])})
    figs["tracks"] = figures.body_tracks(out / "body_tracks.png", tracks)
    return figs


def report_markdown(hexa: Planner, cent: Planner, studies: list[dict], checks, hyp_text: str, rob: dict,
                    figs: dict[str, Path]) -> list[str]:
    noise, trials, k = rob["p"], rob["trials"], rob["n0"]
    sim_n, sim_r = rob["nominal"], rob["robust"]
    lines = ["# Reproduction of *Geometry of contact* with contact_planner", "",
             f"Atlas grids: hexapod {len(hexa.atlas.ax1)}^2, centipede {len(cent.atlas.ax1)}^2; gaits planned "
             "with the potential model, simulated with the full quasi-static model (nonlinear Coulomb balance at "
             "every instant, SE(2) integration, contacts switching at fixed shape). Simulated values are the "
             "first cycle from sample 0 in the start pose's frame.", "",
             "The paper reports about 0.15 BL/cyc forward and 0.15 +- 0.01 BL/cyc sideways for the hexapod, and "
             "about 0.06 BL/cyc sideways for the centipede.", ""]
    for st in studies:
        lines += _table(st)
    lines += ["## Checks", ""]
    for name, ok, detail in checks:
        lines.append(f"- {'PASS' if ok else 'FAIL'}: {name}. {detail}")
    lines += ["", "## The centipede hypothesis", "", f"- {hyp_text}."]
    lines += ["", "## Robustness under execution noise", "",
              f"Each leg ends in the wrong state with probability {noise} per arc (seeded, {trials} trials x "
              f"2 cycles), hexapod lateral N0={k}:", "",
              f"- nominal optimum: dy {sim_n['mean'].dy_bl:+.3f} +- {sim_n['std'].dy_bl:.3f} BL/cyc",
              f"- robust optimum (planned with --contact-noise {noise}): dy {sim_r['mean'].dy_bl:+.3f} +- "
              f"{sim_r['std'].dy_bl:.3f} BL/cyc",
              f"- robustness {'pays' if rob['pays'] else 'does not pay'} here.", ""]
    lines += DEPARTURES + ["## Figures", ""]
    for name, path in figs.items():
        lines.append(f"![{name}]({Path(path).name})")
    return lines


DEPARTURES = [
    "## Where the numbers depart from the paper", "",
    "- The model is the configured geometry (30 cm body, legs of 0.1 BL at the segment midpoints, "
    "mu = 0.35 isotropic, equal load sharing, path radius 60 deg), not parameters tuned to the paper; "
    "the paper's robot lifts and places its feet with some fore-aft excursion and its load is not "
    "shared equally, which this model leaves out.",
    "- The potential model leaves out the curl part of the connection (tens of percent of the field "
    "norm here, see the atlas summary), so potential-model predictions overstate what the line model "
    "and the simulation give; the attribution table says by how much.",
    "- Single gaits that turn by tenths of a radian per cycle travel on arcs: their first-cycle "
    "displacement is shown; over 5 cycles they curve (see body_tracks.png).",
    "- Gaits that do not turn still show a small lateral component in the start pose's frame: the body "
    "frame (mean segment heading) at the start shape is not aligned with the cycle's mean heading.",
    "- The centipede model (6 segments of 10 cm, legs of 3 cm, one travelling wave of 45 deg) is this "
    "project's, not the paper's robot: with legs this long relative to the segment and a full wave "
    "along the body it sidewinds far better than the paper's 0.06 BL/cyc.", "",
]


def _row_summary(r: dict) -> dict:
    out = {k: r[k] for k in ("n0", "switches_used", "steps", "convergence_bl")}
    out["sequence"] = gm.sequence_names(r["sequence"], r["partner"])
    for k in ("potential", "line", "simulated", "norot", "pair"):
        out[k] = r[k].to_dict() if r[k] is not None else None
    return out


def reproduce(out: str | Path, grid: int | None = None, cycles: int = 5, noise: float = 0.1, trials: int = 6,
              log=print, physics: bool = True) -> dict:
    """The whole reproduction: studies, checks, hypothesis, robustness, figures, report.md, summary.json;
    with `physics`, the reality-gap section (the gaits in the MuJoCo world)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    hexa = Planner("hexapod", grid=grid)
    cent = Planner("centipede", grid=grid)
    studies = [study(hexa, "forward", cycles=cycles), study(hexa, "lateral", cycles=cycles),
               study(cent, "lateral", cycles=cycles)]
    log(f"studies simulated in {time.perf_counter() - t0:.1f} s")
    checks = paper_checks(studies, cycles)
    hypothesis, hyp_text = centipede_hypothesis(studies)
    rob = robustness_study(hexa, noise, trials)
    figs = make_figures(out, hexa, studies)
    lines = report_markdown(hexa, cent, studies, checks, hyp_text, rob, figs)
    t1 = time.perf_counter()
    beyond_lines, beyond = beyond_the_paper(hexa.robot, log=log)
    log(f"beyond the paper in {time.perf_counter() - t1:.1f} s")
    gap_rows: list[dict] = []
    if physics:
        from contact_planner.physics.gap import reality_gap_section  # deferred: mujoco

        t2 = time.perf_counter()
        gap_lines, gap_rows = reality_gap_section({"hexapod": hexa, "centipede": cent}, gaits_dir(), log=log)
        beyond_lines += gap_lines
        log(f"reality gap in {time.perf_counter() - t2:.1f} s")
    at = lines.index(DEPARTURES[0])
    lines[at:at] = beyond_lines
    (out / "report.md").write_text("\n".join(lines) + "\n")
    noisy = {k: {**rob[k], "mean": rob[k]["mean"].to_dict(), "std": rob[k]["std"].to_dict()}
             for k in ("nominal", "robust")}
    summary = {
        "report": str(out / "report.md"), "figures": {k: str(v) for k, v in figs.items()},
        "checks": [{"name": n, "pass": bool(ok), "detail": d} for n, ok, d in checks],
        "centipede_hypothesis": hypothesis,
        "studies": [{"robot": st["robot"], "direction": st["direction"],
                     "rows": [_row_summary(r) for r in st["rows"]]} for st in studies],
        "robustness": {"p": noise, **noisy, "pays": rob["pays"]},
        "beyond_the_paper": beyond,
        "reality_gap": gap_rows,
        "time_s": time.perf_counter() - t0,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    for line in lines[: 8 + sum(len(_table(st)) for st in studies)]:
        log(line)
    for name, ok, detail in checks:
        log(f"{'PASS' if ok else 'FAIL'}: {name}. {detail}")
    log(hyp_text)
    return summary
