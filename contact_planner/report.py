"""Reproduction of the paper's results: plan, predict, simulate, compare; report.md and figures.

Studies: hexapod forward, hexapod lateral (sidewinding), centipede lateral, for
N0 = 2..6 switches. For each gait (planned with the potential model): the
prediction of the potential model and of the line-integral model, the full
simulation, the simulation without world rotation (linearised reconstruction
with the true body velocities), and the pair (gait then partner). Error along
the direction of travel is attributed to the curl-free approximation
(potential vs line), the linearisation of the connection (line vs simulation
without rotation) and the rotation during the cycle (the rest).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from . import figures
from . import gait as gm
from .gains import direction_weights
from .planner import Planner
from .simulate import compose_track, cycle_steps, per_cycle_bl, simulate_gait, simulate_noisy

COMPONENTS = ("dx_bl", "dy_bl", "dtheta_rad")


def _along(d: dict, direction: str) -> float:
    c = direction_weights(direction)
    return float(c[0] * d["dx_bl"] + c[1] * d["dy_bl"] + c[2] * d["dtheta_rad"])


def _pred(planner: Planner, gait, field: str) -> dict:
    _, disp = planner.displacements(gait.samples, field)
    return gm.predicted_displacement(disp, gm.robot_labels(planner.robot, gait), planner.robot.body_length)


def study(planner: Planner, direction: str, n0s=range(2, 7), cycles: int = 5) -> dict:
    rows = []
    robot = planner.robot
    for k in n0s:
        res = planner.plan(direction, k, pair=(direction != "turn"))
        g = res.gait
        sim = simulate_gait(robot, g, cycles=cycles)
        norot_steps = cycle_steps(robot, g, sim.steps_per_segment, rotate=False)[0]
        norot = {"dx_bl": float(norot_steps[:, 0].sum() / robot.body_length),
                 "dy_bl": float(norot_steps[:, 1].sum() / robot.body_length),
                 "dtheta_rad": float(norot_steps[:, 2].sum())}
        pair = simulate_gait(robot, [g, res.partner], cycles=2) if res.partner else None
        abba = None
        if res.partner:  # gait, partner, partner, gait: cancels the pair's heading offset too
            seq = [cycle_steps(robot, x, sim.steps_per_segment)[0] for x in (g, res.partner, res.partner, g)]
            abba = per_cycle_bl(np.concatenate(seq), robot.body_length)
            abba = {c: v / 4 for c, v in abba.items()}  # per cycle
        rows.append({
            "n0": k, "switches_used": len(g.switch_indices), "gait": g, "partner": res.partner,
            "potential": _pred(planner, g, "potential"), "line": _pred(planner, g, "line"),
            "simulated": sim.info["cycle_single"], "simulated_mean_5": sim.per_cycle, "norot": norot,
            "pair": {c: v for c, v in pair.per_cycle.items()} if pair else None, "abba": abba,
            "pair_kind": res.pair_kind, "steps": sim.steps_per_segment, "convergence_bl": sim.convergence_bl,
            "sim": sim,
        })
    return {"robot": robot.name, "direction": direction, "rows": rows, "body_length": robot.body_length}


def _fmt(d: dict | None) -> str:
    if d is None:
        return "-"
    return f"{d['dx_bl']:+.3f}, {d['dy_bl']:+.3f}, {d['dtheta_rad']:+.3f}"


def _table(st: dict) -> list[str]:
    lines = [f"### {st['robot']} {st['direction']}", "",
             "(dx BL, dy BL, dtheta rad) per cycle; pair = gait then partner, per cycle",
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


def reproduce(out: str | Path, grid: int | None = None, cycles: int = 5, noise: float = 0.1, trials: int = 6,
              log=print) -> dict:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    hexa = Planner("hexapod", grid=grid)
    cent = Planner("centipede", grid=grid)
    studies = [study(hexa, "forward", cycles=cycles), study(hexa, "lateral", cycles=cycles),
               study(cent, "lateral", cycles=cycles)]
    log(f"studies simulated in {time.perf_counter() - t0:.1f} s")

    checks = []
    hf, hl, cl = studies

    def best(st, key="simulated"):
        return max(st["rows"], key=lambda r: _along(r[key], st["direction"]))

    for st in (hf, hl):
        vals = [_along(r["simulated"], st["direction"]) for r in st["rows"]]
        ok = all(0.05 <= v <= 0.4 for v in vals)
        checks.append((f"{st['robot']} {st['direction']}: simulated BL/cyc along the direction within 0.05..0.4",
                       ok, ", ".join(f"{v:.3f}" for v in vals)))
    # as run in the experiments: the single gait for `cycles` cycles, the pair in ABBA order (4 cycles);
    # both as mean per cycle in the start pose's frame (first-cycle values shown beside them)
    ratios = []
    for r in hf["rows"]:
        single = abs(r["simulated_mean_5"]["dy_bl"]) + abs(r["simulated_mean_5"]["dtheta_rad"])
        first = abs(r["simulated"]["dy_bl"]) + abs(r["simulated"]["dtheta_rad"])
        pair = abs(r["abba"]["dy_bl"]) + abs(r["abba"]["dtheta_rad"])
        ratios.append((r["n0"], single, first, pair))
    # gaits that do not turn are their own mirror partners (the pair is the gait twice): judged on the others
    turning = [x for x in ratios if x[1] > 0.05]
    ok = bool(turning) and all(x[1] >= 10 * x[3] for x in turning)
    checks.append((f"hexapod forward: |dy| + |dtheta| per cycle of the paired gait (ABBA, 4 cycles) at least 10x "
                   f"below the single gait ({cycles} cycles), for the single gaits that drift or turn (> 0.05)", ok,
                   "; ".join(f"N0={n}: single {a:.4f} (first cycle {b:.4f}), pair {c:.4f}"
                             for n, a, b, c in ratios)))
    rot = [(r["n0"], abs(r["simulated"]["dtheta_rad"]), abs(r["pair"]["dtheta_rad"])) for r in hl["rows"]]
    ok = all(b * 10 <= a for _, a, b in rot if a > 1e-3)
    checks.append(("hexapod lateral: net rotation of the rotation-cancelling pair at least 10x below the single gait",
                   ok, "; ".join(f"N0={n}: {a:.4f} vs {b:.2e}" for n, a, b in rot)))
    hb, cb = best(hl), best(cl)
    hv, cv = _along(hb["simulated"], "lateral"), _along(cb["simulated"], "lateral")
    hypothesis = {"supported": bool(cv < hv), "centipede": cv, "hexapod": hv}
    hyp_text = (f"the paper's hypothesis that the centipede's sideways BL/cyc is below the hexapod's is "
                f"{'supported' if cv < hv else 'NOT supported'} by this model: best simulated lateral "
                f"centipede {cv:.3f} BL/cyc (N0={cb['n0']}), hexapod {hv:.3f} (N0={hb['n0']})")

    # robustness under execution noise: nominal optimum vs the planner's robust optimum
    k = 4
    nominal = hexa.plan("lateral", k).gait
    robust = hexa.plan("lateral", k, contact_noise=noise).gait
    sim_n = simulate_noisy(hexa.robot, nominal, noise, trials, cycles=2, seed=1)
    sim_r = simulate_noisy(hexa.robot, robust, noise, trials, cycles=2, seed=1)
    gain_n, gain_r = sim_n["mean"]["dy_bl"], sim_r["mean"]["dy_bl"]
    robustness = {"p": noise, "trials": trials, "n0": k, "nominal": sim_n, "robust": sim_r,
                  "pays": gain_r > gain_n}

    # figures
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
        sim = r["sim"]
        per = len(sim.pose) // cycles
        tracks.append({"pose": sim.pose, "body_length": st["body_length"], "label": f"{label}, single",
                       "cycle_ends": np.arange(0, len(sim.pose), per)})
        if r["partner"] is not None:
            steps = np.concatenate([cycle_steps(hexa.robot, x, sim.steps_per_segment)[0]
                                    for x in [r["gait"], r["partner"]] * ((cycles + 1) // 2)])
            pose = compose_track(steps)
            tracks.append({"pose": pose, "body_length": st["body_length"], "label": f"{label}, with partner",
                           "cycle_ends": np.arange(0, len(pose), len(pose) // (2 * ((cycles + 1) // 2)))})
    figs["tracks"] = figures.body_tracks(out / "body_tracks.png", tracks)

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
              f"- nominal optimum: dy {sim_n['mean']['dy_bl']:+.3f} +- {sim_n['std']['dy_bl']:.3f} BL/cyc",
              f"- robust optimum (planned with --contact-noise {noise}): dy {sim_r['mean']['dy_bl']:+.3f} +- "
              f"{sim_r['std']['dy_bl']:.3f} BL/cyc",
              f"- robustness {'pays' if robustness['pays'] else 'does not pay'} here.", "",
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
              "## Figures", ""]
    for name, path in figs.items():
        lines.append(f"![{name}]({Path(path).name})")
    (out / "report.md").write_text("\n".join(lines) + "\n")
    summary = {
        "report": str(out / "report.md"), "figures": {k: str(v) for k, v in figs.items()},
        "checks": [{"name": n, "pass": bool(ok), "detail": d} for n, ok, d in checks],
        "centipede_hypothesis": hypothesis,
        "studies": [{"robot": st["robot"], "direction": st["direction"],
                     "rows": [{k2: r[k2] for k2 in ("n0", "potential", "line", "simulated", "norot", "pair",
                                                    "switches_used", "steps", "convergence_bl")}
                              for r in st["rows"]]} for st in studies],
        "robustness": {"p": noise, "nominal": sim_n, "robust": sim_r, "pays": robustness["pays"]},
        "time_s": time.perf_counter() - t0,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    for line in lines[: 8 + sum(len(_table(st)) for st in studies)]:
        log(line)
    for name, ok, detail in checks:
        log(f"{'PASS' if ok else 'FAIL'}: {name}. {detail}")
    log(hyp_text)
    return summary
