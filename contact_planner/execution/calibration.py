"""Calibration of the planner's model from runs: probe set -> identify -> re-plan -> run -> before/after table.

The probe set (PROBE_SET): three short statically stable gaits (`stable`, margin PROBE_MARGIN_M, 4 contact
switches, 3 cycles each) in three directions: forward, lateral and a 45 deg heading. Different directions
weigh the friction anisotropy differently (forward travel comes from the along/across balance, lateral
travel from the feet's reach as much as from friction), and each direction's plan uses its own stances, so
together they determine mu_ratio, leg_length_m and the centre of mass (com_offset_m: a heavier head turns
the lateral and diagonal gaits, which the forward one barely does; execution.identify). They are statically
stable so that the robot does not tip onto its lifted feet (a tipped cycle is left out of the fit: the
quasi-static model does not tip). A turning gait is not in the set: in the MuJoCo world a planned turn turns
the other way than the quasi-static model says (a structural gap no value of these parameters closes; see
docs/calibration.md), and the fit would trade the travelling gaits' agreement for it.

The same procedure runs offline (physics.recorded.offline_calibration: the MuJoCo world of a robot YAML with physics the
planner is not told stands in for the robot; physics.recorded makes the run records) and in
`contact-planner loop --probe / --calibrate` (through the action, the records the executor writes).
The error of a prediction is execution.identify.mean_error: |mean predicted - mean measured| / |mean
measured| of the cycle (dx, dy BL, dtheta rad).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from contact_planner.core.robot import RobotModel
from contact_planner.execution import identify as idf
from contact_planner.execution.executed_plan import build_execution
from contact_planner.execution.run_record import RunRecord, cycle_means
from contact_planner.planning.gains import direction_weights
from contact_planner.planning.request import PlanRequest

PROBE_MARGIN_M = 0.005  # static stability margin of the probe gaits (m)


@dataclass(frozen=True)
class GaitSpec:
    """One gait to plan and run (the action goal's plan fields)."""

    label: str
    direction: str
    pair: bool = False
    switches: int = 4
    cycles: int = 3
    stable: bool = False
    stable_margin: float = 0.0
    field_model: str = "potential"  # "true": the true model (static loads about the centre of mass; not a pair)


PROBE_SET = (
    GaitSpec("probe forward", "forward", stable=True, stable_margin=PROBE_MARGIN_M),
    GaitSpec("probe lateral", "lateral", stable=True, stable_margin=PROBE_MARGIN_M),
    GaitSpec("probe heading 45", "45", stable=True, stable_margin=PROBE_MARGIN_M),
)
DEFAULT_REQUESTED = (  # the gaits `--calibrate` re-plans when none is asked: held out of the fit
    GaitSpec("forward 6", "forward", switches=6, stable=True, stable_margin=PROBE_MARGIN_M),
    GaitSpec("lateral pair 6", "lateral", pair=True, switches=6, cycles=4, stable=True, stable_margin=PROBE_MARGIN_M),
    GaitSpec("heading 135", "135", stable=True, stable_margin=PROBE_MARGIN_M),
)
TRUE_MARGIN_M = 0.0115  # the true-model requests' margin: the hexapod's default (loads.default_margin); with
# PROBE_MARGIN_M the calibrated forward re-plan tipped in the lab world (docs/calibration.md)
TRUE_REQUESTED = (  # the same directions planned on the true model (static loads about the fitted centre of mass:
    # the fast models' atlas shares the weight equally and does not see it); a lateral gait, not a pair (the true
    # DP bounds the rotation itself)
    GaitSpec("forward 6 true", "forward", switches=6, stable=True, stable_margin=TRUE_MARGIN_M, field_model="true"),
    GaitSpec("lateral 6 true", "lateral", switches=6, cycles=4, stable=True, stable_margin=TRUE_MARGIN_M,
             field_model="true"),
    GaitSpec("heading 135 true", "135", stable=True, stable_margin=TRUE_MARGIN_M, field_model="true"),
)


def along(direction: str, d) -> float:
    """The displacement's component along the requested direction (BL; rad for turn)."""
    w = direction_weights(direction)
    return float(np.dot(w, np.asarray(d, float)[:3]) / max(float(np.linalg.norm(w)), 1e-12))


def plan_execution(planner, spec: GaitSpec, period_s: float, switch_s: float):
    """The executed cycles of `spec` planned by `planner` (execution.executed_plan.Execution)."""
    req = PlanRequest(direction=spec.direction, contact_switches=spec.switches, pair=spec.pair,
                      stable=spec.stable, stable_margin=spec.stable_margin, field_model=spec.field_model)
    return build_execution(planner.robot, planner.plan(req, progress=False), cycles=spec.cycles,
                           cycle_period_s=period_s, switch_duration_s=switch_s)


def fit_models(robot: RobotModel, records: list[RunRecord], holdout: list[RunRecord], models: list[idf.FitModel],
               runs: list[str], source_text: str) -> tuple[list[idf.FitResult], str]:
    """Each model fitted to `records` from `robot` (`holdout` predicted), and the robot YAML text with every fitted
    value and a note of each fit. The fits are independent: the quasi-static model's reach and friction are
    effective values, not the MuJoCo world's physical ones (its fit pins the world's where the YAML does not:
    FitModel.keeps); from the quasi-static calibration the world fit of the lab probes had landed at a servo gain
    of 13 N m/rad for the world's 4.5, its held-out errors 10-41 % against 1-2 % from the robot's YAML."""
    fits, text = [], source_text
    for m in models:
        fit = idf.identify(robot, records, holdout=holdout, model=m)
        text = idf.calibrated_yaml(robot, fit, runs, text)
        fits.append(fit)
    return fits, text


def gait_row(spec: GaitSpec, rec: RunRecord, model: RobotModel, world: idf.FitModel | None = None) -> dict[str, Any]:
    """Planner prediction, model on the read joints, and measurement of one run (means per cycle); with `world`
    (physics.world_fit.WORLD) also the MuJoCo world of `model` played the run's set-points: what `plan` reports
    as the expected cycle."""
    run = idf.run_input(model, rec, keep_tipped=True)  # a tipped cycle is a measurement: shown, and marked
    meas = cycle_means(rec.cycles, tipped=False)
    tipped = sum(1 for c in rec.cycles if c.get("valid") and c.get("tipped"))
    row: dict[str, Any] = {"gait": spec.label, "direction": spec.direction, "record": str(rec.path or rec.label),
                           "cycles": run.cycles, "excluded": run.excluded, "tipped": tipped}
    if not run.cycles:
        return row
    m = run.measured[run.use]
    pred = np.asarray(rec.predicted, float).reshape(-1, 3)[run.use]
    sim = idf.simulate_cycles(model, run)[run.use]
    row.update({"measured": m.mean(0).tolist(), "predicted": pred.mean(0).tolist(), "model": sim.mean(0).tolist(),
                "planner_error": idf.mean_error(pred, m), "model_error": idf.mean_error(sim, m),
                "along_measured": along(spec.direction, m.mean(0)), "along_predicted": along(spec.direction,
                                                                                           pred.mean(0)),
                "valid_mean": meas})
    if world is not None:
        exp = idf.model_cycles(world, model, idf.prepared_runs(model, [rec], world, keep_tipped=True)[0])[run.use]
        row.update({"expected": exp.mean(0).tolist(), "expected_error": idf.mean_error(exp, m)})
    return row


def _f3(v) -> str:
    return " ".join(f"{x:+6.3f}" for x in v) if v is not None else "     -      -      -"


def comparison_table(before: list[dict], after: list[dict]) -> str:
    """Before/after: per requested gait, the uncalibrated plan and the calibrated re-plan, each predicted
    (planner) and measured, the prediction error (planner; the quasi-static model on the read joints; the MuJoCo
    world of the robot YAML on the set-points, where the rows have it), and how far each went along the
    request."""
    world = any("expected_error" in r for r in before + after)
    lines = ["gait              model         predicted (dx dy dth)  measured (dx dy dth)   planner err  "
             "model err  " + ("MuJoCo err  " if world else "") + "along (BL)"]
    for b, a in zip(before, after, strict=True):
        for tag, r in (("uncalibrated", b), ("calibrated", a)):
            if "measured" not in r:
                lines.append(f"{r['gait']:<17} {tag:<13} no usable cycles ({'; '.join(r['excluded'])})")
                continue
            lines.append(f"{r['gait']:<17} {tag:<13} {_f3(r['predicted'])}  {_f3(r['measured'])}  "
                         f"{r['planner_error']:10.1%}  {r['model_error']:9.1%}  "
                         + (f"{r['expected_error']:10.1%}  " if world else "") + f"{r['along_measured']:+7.3f}"
                         + (f"  ({r['tipped']} of {r['cycles']} cycles TIPPED)" if r.get("tipped") else ""))
        if "measured" in a and "measured" in b:
            gain = a["along_measured"] - b["along_measured"]
            lines.append(f"{'':17} the re-planned gait goes {gain:+.3f} BL per cycle "
                         f"({gain / max(abs(b['along_measured']), 1e-9):+.0%}) along the request")
    return "\n".join(lines)


def summarize(before: list[dict], after: list[dict]) -> dict[str, float]:
    """Mean prediction errors before and after, and the re-planned gaits' mean gain along the request."""
    ok = [(b, a) for b, a in zip(before, after, strict=True) if "measured" in b and "measured" in a]
    if not ok:
        return {}
    mean = lambda xs: float(np.mean(xs))  # noqa: E731
    world = {"expected_error_before": mean([b["expected_error"] for b, _ in ok]),
             "expected_error_after": mean([a["expected_error"] for _, a in ok])} if all(
        "expected_error" in r for pair in ok for r in pair) else {}
    return {**world, "planner_error_before": mean([b["planner_error"] for b, _ in ok]),
            "planner_error_after": mean([a["planner_error"] for _, a in ok]),
            "model_error_before": mean([b["model_error"] for b, _ in ok]),
            "model_error_after": mean([a["model_error"] for _, a in ok]),
            "along_before": mean([b["along_measured"] for b, _ in ok]),
            "along_after": mean([a["along_measured"] for _, a in ok]),
            "gaits": float(len(ok))}
