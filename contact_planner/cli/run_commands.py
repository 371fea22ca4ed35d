"""`contact-planner evaluate RUN`, `runs [DIR]` and `identify RUN...`: recorded runs, offline.

`evaluate` re-evaluates a run record with the evaluation core (run_record.evaluate_record: the same
RunEvaluator as evaluation_node, with the record's evaluation settings) and prints each cycle beside the
live evaluation the record holds (the difference should be 0 up to the bag's nanosecond stamps);
`runs` lists the records under a folder with their per-cycle means. A record that cannot be read is
named with the reason; the others are listed as usual.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from contact_planner.execution import identify as idf
from contact_planner.execution.run_record import (
    RunRecordError,
    cycle_means,
    evaluate_record,
    list_runs,
    read_run,
    report_dict,
)

ROOT = Path(__file__).resolve().parents[2]  # the repository (source tree)
DEFAULT_RUNS = ROOT / "log" / "runs"


def _fmt(c: dict) -> str:
    return f"{c['dx_bl']:+7.3f} {c['dy_bl']:+7.3f} {c['dtheta_rad']:+7.3f}"


def cmd_evaluate(args: argparse.Namespace) -> int:
    try:
        rec = read_run(args.run)
        reports = [report_dict(r) for r in evaluate_record(rec)]
    except RunRecordError as exc:
        print(f"contact-planner: error: {exc}", file=sys.stderr)
        return 1
    live = {int(c["index"]): c for c in rec.cycles}
    diff = [max(abs(r[k] - live[r["index"]][k]) for k in ("dx_bl", "dy_bl", "dtheta_rad"))
            for r in reports if r["index"] in live and r["valid"] and live[r["index"]]["valid"]]
    out: dict[str, Any] = {"run": str(rec.path), "robot": rec.robot, "gait_id": rec.gait_id, "label": rec.label,
           "driver": rec.end_state, "cycles": reports, "mean": cycle_means(reports),
           "live_mean": cycle_means(rec.cycles), "max_difference_from_live": max(diff) if diff else None}
    if args.json:
        print(json.dumps(out, indent=1))
        return 0
    print(f"{rec.path}: {rec.robot} {rec.label} (gait {rec.gait_id}), driver {rec.end_state}, "
          f"{len(rec.joint_t)} joint states, {len(rec.pose_t)} poses")
    print("  cycle   re-evaluated (dx, dy BL, dth rad)   live evaluation              tilt")
    for r in reports:
        lv = live.get(r["index"])
        flag = "" if r["valid"] else f"  invalid: {r['reason']}"
        flag += "  TIPPED" if r["tipped"] else ""
        tilt = f"{math.degrees(r['max_tilt_rad']):5.1f} deg" if math.isfinite(r["max_tilt_rad"]) else "    -"
        print(f"  {r['index'] + 1:>5}   {_fmt(r)}             {_fmt(lv) if lv else '      -       -       -'}"
              f"     {tilt}{flag}")
    m = out["mean"]
    print(f"  mean over {m['cycles']} valid cycles: {_fmt(m)}"
          + (f"; largest difference from the live evaluation {out['max_difference_from_live']:.2e}"
             if diff else "; no live evaluation to compare"))
    return 0


def cmd_runs(args: argparse.Namespace) -> int:
    root = Path(args.dir)
    found = list_runs(root)
    if args.json:
        print(json.dumps([{"run": str(f), "error": e, **({"summary": s} if s else {})} for f, s, e in found],
                         indent=1))
        return 0
    if not found:
        print(f"no run records under {root}")
        return 0
    print(f"{'run':<44} {'robot':<10} {'gait':<22} {'driver':<9} {'valid':>5}  mean dx, dy (BL), dth (rad)")
    for f, s, e in found:
        name = str(f.relative_to(root)) if f != root and f.is_relative_to(root) else str(f)
        if s is None:
            print(f"{name:<44} UNREADABLE: {e}")
            continue
        m = s.get("mean") or {}
        valid = f"{m.get('cycles', 0)}/{s.get('cycles_planned', '?')}"
        mean = _fmt(m) if m.get("cycles") else "      -       -       -"
        print(f"{name:<44} {s.get('robot', '?'):<10} {s.get('label', ''):<22} {s.get('driver', '?'):<9} "
              f"{valid:>5}  {mean}")
    bad = sum(1 for _f, s, _e in found if s is None)
    print(f"{len(found)} run records" + (f", {bad} unreadable" if bad else ""))
    return 0


def add_parser(sub) -> None:
    """Register `evaluate` and `runs` on the CLI's subparsers."""
    ev = sub.add_parser("evaluate", help="re-evaluate a recorded run offline (the evaluation node's core)")
    ev.add_argument("run", help="a run record folder (log/runs/<stamp>-<gait>)")
    ev.add_argument("--json", action="store_true", help="print the cycles as JSON")
    ev.set_defaults(func=cmd_evaluate)
    ru = sub.add_parser("runs", help="list the recorded runs with their per-cycle means")
    ru.add_argument("dir", nargs="?", default=str(DEFAULT_RUNS), help="folder of run records (default log/runs)")
    ru.add_argument("--json", action="store_true", help="print the list as JSON")
    ru.set_defaults(func=cmd_runs)


def fit_model(name: str) -> idf.FitModel:
    """The model `identify --model NAME` fits: quasi-static (execution.identify) or mujoco (physics.world_fit)."""
    if name == "mujoco":
        from contact_planner.physics.world_fit import WORLD  # deferred: mujoco

        return WORLD
    return idf.QUASI_STATIC


def cmd_identify(args) -> int:
    try:
        model = fit_model(args.model)
        given = [s.strip() for s in args.params.split(",") if s.strip()] if args.params else None
        names = idf.check_names(given, model=model)
        records = idf.load_records(args.runs)
        holdout = idf.load_records(args.holdout) if args.holdout else []
        robot = idf.robot_of_records(records, args.robot)
        fit = idf.identify(robot, records, names, holdout=holdout, level=args.level, keep_tipped=args.keep_tipped,
                           cross_validate=not args.no_cross_validation, model=model)
        text = idf.calibrated_yaml(robot, fit, [str(r.path.name if r.path else r.gait_id) for r in records],
                               Path(robot.source).read_text())
    except (idf.IdentificationError, RunRecordError) as exc:
        print(f"contact-planner identify: error: {exc}", file=sys.stderr)
        return 2
    Path(args.out).write_text(text)
    if args.json:
        print(json.dumps({**fit.to_dict(), "out": args.out}, indent=1))
    else:
        print(idf.format_fit(fit))
        print(f"written {args.out}")
    return 0


def add_identify_parser(sub) -> None:
    """Register `identify` on the CLI's subparsers."""
    p = sub.add_parser("identify", help="fit the model's free parameters to recorded runs; write a calibrated "
                                        "robot YAML")
    p.add_argument("runs", nargs="*", help="run record folders (or folders of them)")
    p.add_argument("--model", choices=("quasi-static", "mujoco"), default="quasi-static",
                   help="the model fitted: quasi-static (the planner's: friction anisotropy, reach, centre of mass; "
                        "driven by the read joints) or mujoco (the physics world behind `plan`'s expected cycle: "
                        "floor friction, head mass, servo gain; driven by the set-points the driver wrote)")
    p.add_argument("--params", default=None,
                   help=f"comma-separated parameters (quasi-static: default {','.join(idf.DEFAULT_PARAMETERS)}, "
                        f"com_offset_m only under load: static; known: {', '.join(idf.PARAMETERS)}; mujoco: "
                        f"mu, head_mass_factor, servo_kp_nm_per_rad)")
    p.add_argument("--out", required=True, help="the calibrated robot YAML to write")
    p.add_argument("--robot", default=None, help="the model to fit (default: the runs' robot)")
    p.add_argument("--holdout", nargs="*", default=None, help="run records predicted, not fitted")
    p.add_argument("--level", type=float, default=0.95, help="confidence level of the intervals")
    p.add_argument("--keep-tipped", action="store_true", help="fit cycles the evaluation marked tipped too")
    p.add_argument("--no-cross-validation", action="store_true",
                   help="without --holdout: do not leave each run out once")
    p.add_argument("--json", action="store_true", help="print the fit as JSON")
    p.set_defaults(func=cmd_identify)
